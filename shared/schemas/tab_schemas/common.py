"""Types every contract shares: artifact references, the error envelope, health and accounting."""

from __future__ import annotations

from pathlib import PurePosixPath
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

#: Longest file or folder name the filesystems we run on accept (ext4, xfs: 255 bytes); longer is a 422, not an OSError.
MAX_NAME_BYTES = 255


def _check_artifact_ref(value: str) -> str:
    """Refuse references that could leave the data root before any file is touched.

    Symlink escapes can only be detected against the real filesystem; `tab_common.artifacts.resolve_ref`
    does that second check.
    """
    if not value or value.strip() != value:
        raise ValueError("artifact reference must be a non-empty path without surrounding spaces")
    if "\\" in value or "\x00" in value:
        raise ValueError("artifact reference must use '/' separators and no NUL bytes")
    path = PurePosixPath(value)
    if path.is_absolute() or value.startswith("~"):
        raise ValueError("artifact reference must be relative to the data root, not absolute")
    if any(part == ".." for part in path.parts):
        raise ValueError("artifact reference must not contain '..'")
    if any(len(part.encode()) > MAX_NAME_BYTES for part in path.parts):
        raise ValueError(f"artifact reference has a path component longer than {MAX_NAME_BYTES} bytes")
    return path.as_posix()


ArtifactRef = Annotated[
    str,
    Field(
        max_length=1024,
        description="Path relative to the data root (TAB_DATA_DIR), '/'-separated; no '..', no absolute path.",
        examples=["scenes/synth0000_00/00012.jpg", "jobs/3f2a.../masks/00012.png"],
    ),
    AfterValidator(_check_artifact_ref),
]

#: What a scene id may be (also its folder name under scenes/ and unpacked/): the one spelling of the rule, which
#: the agent's path parameters and upload form and the scene readers take from here.
SCENE_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"
SCENE_ID_MAX_LENGTH = 128

SceneId = Annotated[
    str,
    Field(
        min_length=1,
        max_length=SCENE_ID_MAX_LENGTH,
        pattern=SCENE_ID_PATTERN,
        description="Scene identifier: letters, digits, '_', '.', '-'.",
        examples=["scene0050_00"],
    ),
]

#: A number a client sends: NaN and infinities are refused (they reach numpy as silent garbage or crash casts).
Finite = Annotated[float, Field(allow_inf_nan=False)]

Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3, description="(x, y, z)")]
Pixel = Annotated[list[Finite], Field(min_length=2, max_length=2, description="(u, v) pixel, x right, y down")]
BoxXYXY = Annotated[
    list[Finite], Field(min_length=4, max_length=4, description="(x1, y1, x2, y2) pixels in the colour image")
]
Matrix4 = Annotated[
    list[Annotated[list[Finite], Field(min_length=4, max_length=4)]],
    Field(min_length=4, max_length=4, description="row-major 4x4 homogeneous matrix"),
]


class StrictModel(BaseModel):
    """Base of every contract: unknown fields are refused so that typos surface as 422s."""

    model_config = ConfigDict(extra="forbid")


class ErrorBody(BaseModel):
    """The one error shape of every service: a stable machine-readable code and a human message."""

    code: str = Field(description="Stable snake_case code, e.g. 'scene_not_found'.")
    message: str = Field(description="Human-readable explanation.")
    details: dict[str, Any] | None = Field(default=None, description="Machine-readable context (field, limits).")


class ErrorResponse(BaseModel):
    """Error envelope: `{"error": {"code", "message", "details"}}`."""

    error: ErrorBody


class CheckResult(BaseModel):
    """Readiness of one dependency (Redis, a downstream service, a model)."""

    name: str
    ok: bool
    detail: str | None = None


class Health(BaseModel):
    """Answer of /healthz (process alive) and /readyz (dependencies ready)."""

    status: Literal["ok", "unavailable"]
    service: str
    version: str
    checks: list[CheckResult] = Field(default_factory=list)


class ModelAccounting(BaseModel):
    """What one or more model calls cost; summed by the agent per job."""

    model_calls: int = 0
    images: int = 0
    frames: int = Field(default=0, description="Frames processed (vision) or shown (VLM).")
    cache_hits: int = 0
    prompt_tokens: int = 0
    cached_prompt_tokens: int = Field(
        default=0, description="Of `prompt_tokens`, those the VLM server reused from its prefix cache."
    )
    completion_tokens: int = 0
    retries: int = 0
    latency_ms: float = 0.0

    def __add__(self, other: ModelAccounting) -> ModelAccounting:
        return ModelAccounting(
            **{name: getattr(self, name) + getattr(other, name) for name in ModelAccounting.model_fields}
        )


__all__ = [
    "MAX_NAME_BYTES",
    "SCENE_ID_MAX_LENGTH",
    "SCENE_ID_PATTERN",
    "ArtifactRef",
    "BoxXYXY",
    "CheckResult",
    "ErrorBody",
    "ErrorResponse",
    "Finite",
    "Health",
    "Matrix4",
    "ModelAccounting",
    "Pixel",
    "SceneId",
    "StrictModel",
    "Vec3",
]
