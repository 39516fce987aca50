"""Settings of the geometry service (environment variables TAB_GEOMETRY_*, plus the shared TAB_DATA_DIR)."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import SettingsConfigDict

from tab_common.settings import ServiceSettings


class Settings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="TAB_GEOMETRY_", extra="ignore", env_file=None)

    port: int = Field(default=8002, description="Port of the HTTP server.")
    depth_cache_frames: int = Field(
        default=320,
        ge=0,
        description="Decoded depth frames kept in memory (640x480: 1.2 MB each); one 300-frame scene fits.",
    )
    camera_cache_scenes: int = Field(default=8, ge=1, description="Scenes whose camera constants stay in memory.")
    io_threads: int = Field(default=2, ge=1, le=32, description="Threads decoding and back-projecting frames.")
