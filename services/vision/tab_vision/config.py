"""Settings of the vision service (env prefix TAB_VISION_); the README's configuration table is generated from them."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import NoDecode, SettingsConfigDict

from tab_common.settings import ServiceSettings

BACKEND_NAMES = ("sam3", "sam3_tracker", "sam", "groundingdino", "oracle")


class Settings(ServiceSettings):
    model_config = SettingsConfigDict(env_prefix="TAB_VISION_", extra="ignore", env_file=None)

    port: int = Field(default=8001, description="Port of the HTTP server.")
    backends: Annotated[list[str], NoDecode] = Field(
        default=["oracle"],
        description="Backends to load, comma-separated: sam3, sam3_tracker, sam, groundingdino, oracle.",
    )
    default_segment: str | None = Field(default=None, description="Default text-segmentation backend.")
    default_points: str | None = Field(default=None, description="Default point-prompt backend.")
    default_detect: str | None = Field(default=None, description="Default detection backend.")
    sam3_model: str = Field(default="facebook/sam3", description="SAM3 weights: a local directory or a hub id.")
    sam3_tracker_model: str = Field(
        default="facebook/sam3", description="SAM3 tracker (point prompts) weights: a local directory or a hub id."
    )
    sam_model: str = Field(default="facebook/sam-vit-base", description="SAM v1 weights: a directory or a hub id.")
    groundingdino_model: str = Field(
        default="IDEA-Research/grounding-dino-base", description="GroundingDINO weights: a directory or a hub id."
    )
    local_files_only: bool = Field(default=False, description="Never contact the hub (offline hosts).")
    device: str = Field(default="auto", description="'auto' (cuda if available), 'cpu', 'cuda' or 'cuda:N'.")
    dtype: Literal["auto", "bfloat16", "float16", "float32"] = Field(
        default="auto", description="Model dtype; 'auto' = bfloat16 on GPU, float32 on CPU."
    )
    batch_size: int = Field(default=8, ge=1, le=256, description="Frames per model forward pass.")
    embedding_cache_mb: int = Field(
        default=8192, ge=0, le=1 << 20, description="Memory for reused per-frame image embeddings, on the model's "
        "device (tab_vision.embeddings; SAM3's ViT output is ~11 MB a frame, so 8 GiB holds ~790 frames); 0: off."
    )
    mask_threshold: float = Field(default=0.5, ge=0.0, le=1.0, description="Mask probability binarisation level.")
    dedupe_iou: float = Field(
        default=0.7, ge=0.0, le=1.0, description="Drop an instance overlapping a better one above this mask/box IoU."
    )
    warmup: bool = Field(default=True, description="Run one dummy forward pass per model at startup.")
    max_concurrency: int = Field(default=4, ge=1, description="Requests served at once by this replica; more get 429.")
    retry_after_s: float = Field(default=1.0, gt=0, description="Retry-After sent with 429 busy answers.")

    oracle_profile: Literal["realistic", "perfect"] = Field(
        default="realistic",
        description="Oracle simulator: `realistic` errs like a segmentation model (content-dependent misses, spill, "
        "class confusions, scores by visible fraction; docs/simulators.md), `perfect` returns the ground truth.",
    )
    oracle_seed: int = Field(default=0, description="Oracle simulator: seed of its imperfections.")
    oracle_mask_px: int = Field(
        default=0, ge=-50, le=50, description="Oracle simulator: dilate (>0) or erode (<0) masks by this many pixels."
    )
    oracle_spill_px: int = Field(
        default=0, ge=0, le=50, description="Oracle simulator: masks spill this many pixels into touching instances."
    )
    oracle_miss_rate: float = Field(default=0.0, ge=0, le=1, description="Oracle simulator: P(instance missed).")
    oracle_false_positive_rate: float = Field(
        default=0.0, ge=0, le=1, description="Oracle simulator: P(one wrong-class instance added per frame)."
    )
    oracle_score: float = Field(default=0.9, ge=0, le=1, description="Oracle simulator: score of a true instance.")
    oracle_false_positive_score: float = Field(
        default=0.6, ge=0, le=1, description="Oracle simulator: score of a false positive."
    )
    oracle_score_jitter: float = Field(default=0.0, ge=0, le=1, description="Oracle simulator: uniform score noise.")
    oracle_min_pixels: int = Field(default=1, ge=1, description="Oracle simulator: smallest visible instance.")
    oracle_batch_cost_s: float = Field(
        default=0.0, ge=0, description="Oracle simulator latency model: seconds per batch (benchmarks)."
    )
    oracle_frame_cost_s: float = Field(
        default=0.0, ge=0, description="Oracle simulator latency model: seconds per frame (benchmarks)."
    )
    oracle_head_frame_cost_s: float | None = Field(
        default=None, ge=0, description="Oracle simulator latency model: seconds per frame whose image embedding "
        "is reused (benchmarks); unset: as a frame from pixels."
    )

    @field_validator("backends", mode="before")
    @classmethod
    def _split(cls, value: object) -> object:
        """Accept the env form 'oracle,sam3' as well as a JSON list."""
        if isinstance(value, str) and not value.strip().startswith("["):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("backends")
    @classmethod
    def _known(cls, value: list[str]) -> list[str]:
        unknown = sorted(set(value) - set(BACKEND_NAMES))
        if unknown:
            raise ValueError(f"unknown backends {unknown}; known: {list(BACKEND_NAMES)}")
        return list(dict.fromkeys(value))


__all__ = ["BACKEND_NAMES", "Settings"]
