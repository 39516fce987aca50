"""Settings of the vlm-proxy (env prefix TAB_VLM_); the README's configuration table is generated from these."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import SettingsConfigDict

from tab_common.settings import ServiceSettings

BackendKind = Literal["openai", "transformers"]
StructuredOutput = Literal["json_schema", "guided_choice", "structured_outputs", "none"]


class Settings(ServiceSettings):
    """One settings object for the service and both backends (vLLM-style single config, not 15 kwargs)."""

    model_config = SettingsConfigDict(env_prefix="TAB_VLM_", extra="ignore")

    port: int = Field(default=8003, description="Port of the HTTP server.")
    max_body_kb: int = Field(
        default=4096, ge=1, description="Largest request body in KiB (a long ReAct conversation is a few hundred)."
    )
    backend: BackendKind = Field(
        default="openai", description="'openai': any OpenAI-compatible server; 'transformers': Qwen-VL in process."
    )
    base_url: str = Field(
        default="http://127.0.0.1:8010/v1",
        description="OpenAI-compatible base URL ending in /v1 (vLLM, SGLang, Ollama, OpenAI, the simulated VLM).",
    )
    model: str = Field(
        default="Qwen/Qwen3-VL-32B-Instruct",
        description="Model name sent to the server; for the transformers backend a local folder or hub id.",
    )
    api_key: SecretStr | None = Field(default=None, description="Bearer token for the server, if it needs one.")
    structured_output: StructuredOutput = Field(
        default="json_schema",
        description="How answers are constrained: 'json_schema' (OpenAI `response_format`; vLLM, SGLang, OpenAI), "
        "'guided_choice' (vLLM < 0.12 `guided_choice`/`guided_json`, removed in v0.12.0), 'structured_outputs' "
        "(vLLM >= 0.11 `structured_outputs` choice/json), or 'none' (prompt only, e.g. Ollama). Choice lists "
        "constrain yes/no and mark ids.",
    )
    timeout_s: float = Field(default=120.0, gt=0, description="Deadline of one model call, seconds.")
    connect_timeout_s: float = Field(default=5.0, gt=0, description="TCP connect timeout to the server, seconds.")
    concurrency: int = Field(
        default=8, ge=1, le=512, description="Model calls in flight at once (all requests together)."
    )
    max_connections: int = Field(default=64, ge=1, description="HTTP connection pool size to the server.")
    retry_after_s: float = Field(default=5.0, gt=0, description="Retry-After sent with 503 when the VLM is down.")
    parse_retries: int = Field(
        default=1, ge=0, le=3, description="Extra calls after an unparseable reply (with a corrective message)."
    )
    max_pixels: int = Field(
        default=1_310_720,
        ge=3136,
        description="Pixel budget per image; larger images are downscaled before JPEG encoding "
        "(a 1296x968 ScanNet frame passes untouched).",
    )
    max_images: int = Field(
        default=24,
        ge=1,
        le=1000,
        description="Images one model call may carry: the server's per-prompt limit (vLLM --limit-mm-per-prompt "
        "'{\"image\": N}'); a call above it is refused with 422 too_many_images before it reaches the server.",
    )
    clip_as_video: bool = Field(
        default=True,
        description="Send Semantic Temporal Expansion's reference clip as one video input (vLLM `video/jpeg` "
        "frames), as the paper's code does, instead of one image per frame.",
    )
    video_max_pixels: int = Field(
        default=786_432,
        ge=3136,
        description="Pixel budget per reference-clip frame sent as video: 1024x768, the reference code's size "
        "(Qwen3-VL's 768 tokens per pair of frames).",
    )
    jpeg_quality: int = Field(default=90, ge=30, le=100, description="JPEG quality of re-encoded images.")
    image_cache_size: int = Field(
        default=512, ge=0, description="Encoded images kept in memory (reference clips are re-sent every step)."
    )
    prompts_dir: Path | None = Field(
        default=None, description="Folder of template overrides (`{% extends %}` ours and replace one block)."
    )
    temperature: float = Field(default=0.0, ge=0, le=2, description="Sampling temperature (0: deterministic).")
    max_tokens_parse_query: int = Field(default=512, ge=1, description="Token cap of a query parse.")
    max_tokens_yes_no: int = Field(default=16, ge=1, description="Token cap of a yes/no judgment.")
    max_tokens_score: int = Field(default=64, ge=1, description="Token cap of a score judgment.")
    max_tokens_mark: int = Field(default=16, ge=1, description="Token cap of a mark choice.")
    device: str = Field(default="auto", description="transformers backend: 'auto', 'cpu', 'cuda', 'cuda:1'.")
    dtype: Literal["auto", "bfloat16", "float16", "float32"] = Field(
        default="auto", description="transformers backend: weights dtype ('auto': bfloat16 on GPU, float32 on CPU)."
    )


__all__ = ["BackendKind", "Settings", "StructuredOutput"]
