"""Settings every service has; each service subclasses this with its own env prefix (TAB_<SERVICE>_...)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class ServiceSettings(BaseSettings):
    """Fields shared by all services. `TAB_DATA_DIR` and `TAB_LOG_LEVEL` are read without a service prefix."""

    model_config = SettingsConfigDict(extra="ignore", env_file=None)

    data_dir: Path = Field(
        default=Path("var/data"),
        validation_alias="TAB_DATA_DIR",
        description="Data root shared by all services (scenes/, jobs/, cache/, registry/).",
    )
    log_level: str = Field(default="INFO", validation_alias="TAB_LOG_LEVEL", description="Python log level.")
    log_json: bool = Field(default=True, validation_alias="TAB_LOG_JSON", description="One JSON object per line.")
    host: str = Field(default="127.0.0.1", description="Bind address of the HTTP server.")
    port: int = Field(default=8000, description="Port of the HTTP server.")


__all__ = ["ServiceSettings"]
