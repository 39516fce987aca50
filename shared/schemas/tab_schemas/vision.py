"""Contract of the vision service: text-prompted segmentation, point-prompted segmentation, detection, marks and
box pictures.

Masks travel as artifact references (PNG, 0/255, colour-image resolution) written under the data root,
never as JSON arrays of pixels. Frames are addressed by (scene_id, frame index) of the normalised scene.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field, model_validator

from tab_schemas.common import ArtifactRef, BoxXYXY, Finite, ModelAccounting, Pixel, SceneId, StrictModel

FrameIndex = Annotated[int, Field(ge=0)]


def _check_prompt(value: str) -> str:
    """A prompt of only whitespace is as empty as '' (a model would segment nothing meaningful)."""
    if not value.strip():
        raise ValueError("prompt must contain a non-space character")
    return value


Prompt = Annotated[
    str,
    Field(min_length=1, max_length=200, description="Text prompt, e.g. a target class."),
    AfterValidator(_check_prompt),
]
Threshold = Annotated[float, Field(ge=0.0, le=1.0)]


class Instance(StrictModel):
    """One segmented or detected instance in one frame; `id` is its position in the frame's list."""

    id: int = Field(ge=0)
    score: float = Field(ge=0.0, le=1.0)
    box_xyxy: BoxXYXY
    area: int = Field(ge=0, description="Mask pixels (0 for detection-only results).")
    mask: ArtifactRef | None = Field(default=None, description="PNG mask; None in presence-only mode.")
    label: str | None = None


class FrameInstances(StrictModel):
    frame: FrameIndex
    instances: list[Instance]
    cached: bool = False


class SegmentRequest(StrictModel):
    """Segment every instance of a text prompt in many frames (SAM3 text mode or the oracle simulator)."""

    scene_id: SceneId
    frames: list[FrameIndex] = Field(min_length=1, max_length=2000)
    prompt: Prompt
    threshold: Threshold = 0.5
    backend: str | None = Field(default=None, description="Backend name; None = the service's default.")
    presence_only: bool = Field(default=False, description="Only scores and boxes, no mask files (filtering).")
    use_cache: bool = Field(default=True, description="False recomputes (benchmarks of the reference schedule).")


class SegmentResponse(StrictModel):
    backend: str
    model: str
    results: list[FrameInstances]
    accounting: ModelAccounting


class EncodeRequest(StrictModel):
    """Compute and keep the image embeddings of frames before any prompt asks for them (SAM3's ViT trunk, the
    part of a frame's cost that does not depend on the prompt), so that the text or point prompts that follow
    on the same replica pay only for the heads (tab_vision.embeddings). Nothing is returned but the counts."""

    scene_id: SceneId
    frames: list[FrameIndex] = Field(min_length=1, max_length=2000)
    backend: str | None = Field(default=None, description="Text segmenter whose embeddings; None = the default.")


class EncodeResponse(StrictModel):
    backend: str
    model: str
    encoded: int = Field(ge=0, description="Frames whose embeddings were computed by this request.")
    held: int = Field(ge=0, description="Frames whose embeddings this replica already kept (no work).")
    reusable: bool = Field(description="False when the backend or the replica keeps no image embeddings "
                           "(then the request did nothing and costs nothing).")
    accounting: ModelAccounting


class PointPrompt(StrictModel):
    """Prompts for one mask in one frame: positive/negative points and/or a box, colour-image pixels."""

    frame: FrameIndex
    points: list[Pixel] = Field(default_factory=list, max_length=64)
    labels: list[Literal[0, 1]] | None = Field(default=None, description="1 positive, 0 negative; default all 1.")
    box_xyxy: BoxXYXY | None = None

    @model_validator(mode="after")
    def _check(self) -> PointPrompt:
        if not self.points and self.box_xyxy is None:
            raise ValueError("a prompt needs at least one point or a box")
        if self.labels is not None and len(self.labels) != len(self.points):
            raise ValueError("labels must have one entry per point")
        return self


class SegmentPointsRequest(StrictModel):
    scene_id: SceneId
    prompts: list[PointPrompt] = Field(min_length=1, max_length=500)
    backend: str | None = None
    use_cache: bool = True


class PointMask(StrictModel):
    """The mask answering one point prompt; `mask` is None when the model found nothing there."""

    frame: FrameIndex
    score: float = Field(ge=0.0, le=1.0)
    mask: ArtifactRef | None
    box_xyxy: BoxXYXY | None
    area: int = Field(ge=0)
    cached: bool = False


class SegmentPointsResponse(StrictModel):
    backend: str
    model: str
    results: list[PointMask]
    accounting: ModelAccounting


class DetectRequest(StrictModel):
    """Open-vocabulary detection (GroundingDINO or the oracle simulator)."""

    scene_id: SceneId
    frames: list[FrameIndex] = Field(min_length=1, max_length=2000)
    prompt: Prompt
    threshold: Threshold = 0.35
    text_threshold: Threshold = 0.25
    backend: str | None = None
    use_cache: bool = Field(default=True, description="False recomputes (benchmarks of the reference schedule).")


class DetectResponse(StrictModel):
    backend: str
    model: str
    results: list[FrameInstances]
    accounting: ModelAccounting


class Mark(StrictModel):
    id: int = Field(ge=0)
    box_xyxy: BoxXYXY
    mask: ArtifactRef | None = None


class MarksRequest(StrictModel):
    """Render the Set-of-Marks image the VLM sees, or (style 'target') only the chosen instance's box."""

    scene_id: SceneId
    frame: FrameIndex
    marks: list[Mark] = Field(max_length=200)
    style: Literal["marks", "target"] = "marks"
    out: ArtifactRef | None = Field(default=None, description="Where to write the PNG; default under cache/.")


class MarksResponse(StrictModel):
    image: ArtifactRef
    width: int
    height: int


class BackendInfo(StrictModel):
    name: str
    kind: Literal["segment", "segment_points", "detect"]
    model: str
    identity: str | None = Field(
        default=None, description="What the result cache keys on: weights revision and output-changing settings."
    )
    device: str
    dtype: str
    ready: bool


class BackendList(StrictModel):
    data: list[BackendInfo]
    default_segment: str | None
    default_points: str | None
    default_detect: str | None


#: A corner index of a 3D box (its 8 corners as the geometry service lists them).
CornerIndex = Annotated[int, Field(ge=0, le=7)]


class BoxView(StrictModel):
    """One frame of the box picture: the box's 8 corners projected into that frame's colour image."""

    frame: FrameIndex
    pixels: list[Pixel] = Field(min_length=8, max_length=8, description="Colour-image pixel of each corner.")
    depths: list[Finite] = Field(
        min_length=8, max_length=8, description="Camera z of each corner; an edge is drawn only when both ends are > 0."
    )


class BoxViewsRequest(StrictModel):
    """Draw a 3D box's edges into a few frames, tiled two per row: the job's `box_views` picture. The agent
    projects the corners (geometry's /v1/project) and says which corner pairs are edges; pixels are drawn here."""

    scene_id: SceneId
    views: list[BoxView] = Field(min_length=1, max_length=8)
    edges: list[tuple[CornerIndex, CornerIndex]] = Field(min_length=1, max_length=28)
    out: ArtifactRef | None = Field(default=None, description="Where to write the PNG; default under cache/.")


class BoxViewsResponse(StrictModel):
    image: ArtifactRef
    width: int
    height: int


__all__ = [
    "BackendInfo",
    "BackendList",
    "BoxView",
    "BoxViewsRequest",
    "BoxViewsResponse",
    "CornerIndex",
    "DetectRequest",
    "DetectResponse",
    "EncodeRequest",
    "EncodeResponse",
    "FrameInstances",
    "Instance",
    "Mark",
    "MarksRequest",
    "MarksResponse",
    "PointMask",
    "PointPrompt",
    "SegmentPointsRequest",
    "SegmentPointsResponse",
    "SegmentRequest",
    "SegmentResponse",
]
