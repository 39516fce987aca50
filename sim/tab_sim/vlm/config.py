"""Settings of the simulated VLM (env prefix TAB_SIMVLM_): error modes, latency model, visibility thresholds."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

GarbleStyle = Literal["garbage", "fenced", "prose", "mixed"]


class SimVLMSettings(BaseSettings):
    """The `realistic` profile (default) perceives with content-dependent errors (`tab_sim.vlm.perception`);
    `perfect` perceives every shown object exactly. Either way it judges only what the shown frames show.
    The uniform error modes below (wrong yes/no, wrong mark, score noise, garbling) are an optional floor on top,
    off by default."""

    model_config = SettingsConfigDict(env_prefix="TAB_SIMVLM_", extra="ignore", populate_by_name=True)

    data_dir: Path = Field(
        default=Path("var/data"),
        validation_alias=AliasChoices("TAB_SIMVLM_DATA_DIR", "TAB_DATA_DIR"),
        description="Data root whose registered scenes (with ground truth) the simulated VLM knows.",
    )
    host: str = Field(default="127.0.0.1", description="Bind address.")
    port: int = Field(default=8010, description="Port.")
    model_name: str = Field(default="simulated-vlm", description="Name listed by GET /v1/models.")
    profile: Literal["realistic", "perfect"] = Field(
        default="realistic",
        description="realistic: misses small and occluded objects, misjudges colours and near-ties, confuses "
        "look-alike instances (docs/simulators.md); perfect: perceives every shown object exactly.",
    )
    seed: int = Field(default=0, description="Seed of every error draw (with the request content).")
    wrong_yes_no_rate: float = Field(default=0.0, ge=0, le=1, description="Probability a yes/no answer is flipped.")
    wrong_mark_rate: float = Field(default=0.0, ge=0, le=1, description="Probability a mark answer is another id.")
    score_noise: float = Field(default=0.0, ge=0, description="Std-dev of Gaussian noise on scores (clipped 0..5).")
    unparseable_rate: float = Field(
        default=0.0, ge=0, le=1, description="Probability a reply is garbled in `unparseable_style`."
    )
    unparseable_style: GarbleStyle = Field(
        default="garbage",
        description="garbage: no answer at all; fenced: ```json fences; prose: answer wrapped in prose; mixed: any.",
    )
    call_latency_ms: float = Field(default=0.0, ge=0, description="Fixed cost of one call.")
    image_latency_ms: float = Field(default=0.0, ge=0, description="Extra cost per image in the call.")
    extra_latency_ms: float = Field(default=0.0, ge=0, description="Extra delay on every call (slow-server mode).")
    capacity: int = Field(default=64, ge=1, description="Calls served at once; excess calls wait (server batch).")
    prefill_tokens_per_s: float = Field(
        default=0.0, ge=0, description="Prompt tokens per second, shared by the calls in flight (0: no prefill "
        "time; benchmarks: tab_sim.latency)."
    )
    decode_ms_per_token: float = Field(default=0.0, ge=0, description="Milliseconds per reply token per call.")
    prefix_cache_tokens: int = Field(
        default=0, ge=0, description="KV-cache tokens of the server's prefix cache (0: off; benchmarks: "
        "tab_sim.latency)."
    )
    clear_pixels: int = Field(default=20_000, ge=1, description="Pixels at which a target is 'clearly visible' (5).")
    tokens_per_image: int = Field(
        default=1200, ge=0, description="Prompt tokens counted per image (Qwen3-VL on a 1280x960 frame)."
    )
    tokens_per_video_frame: int = Field(
        default=384, ge=0, description="Prompt tokens per video frame (Qwen3-VL: 768 per pair of 1024x768 frames)."
    )
    thumb_size: tuple[int, int] = Field(default=(32, 24), description="Thumbnail (w, h) used to identify frames.")


__all__ = ["GarbleStyle", "SimVLMSettings"]
