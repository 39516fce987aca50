"""The pipeline's typed state: every structured value a tool produces, held by handle, never re-typed by the LLM."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

from tab_agent.pipeline.schedule import SCHEDULES, Schedule
from tab_schemas.agent import GroundOptions, GroundRequest
from tab_schemas.geometry import BBoxResponse, MaskedFrame, ReconstructResponse
from tab_schemas.scene import FrameRecord, SceneModel
from tab_schemas.vision import FrameInstances
from tab_schemas.vlm import FrameImage, ParsedQuery


@dataclass(frozen=True)
class Track:
    """The target instance in one frame: its box, its mask, and the 'target'-style image shown to the VLM."""

    frame: int
    box_xyxy: list[float]
    mask: str | None
    instance_id: int
    image: str | None = None


@dataclass
class EarlyFineFilter:
    """The fine filter's judgments started while the coarse filter was still segmenting
    (`Schedule.early_fine_filter`): the frames sent and the answers to come, for one coarse threshold."""

    threshold: float
    frames: list[int]
    task: asyncio.Task[list[int]]

    def cancel(self) -> None:
        self.task.cancel()


@dataclass
class PipelineState:
    """What the tools have established so far for one job."""

    request: GroundRequest
    scene: SceneModel
    job_id: str
    parsed: ParsedQuery | None = None
    frames: list[int] = field(default_factory=list)
    threshold: float = 0.5
    coarse_attempts: list[tuple[float, int]] = field(default_factory=list)
    segments: dict[tuple[str, float, bool], dict[int, FrameInstances]] = field(default_factory=dict)
    frame_sets: dict[str, list[int]] = field(default_factory=dict)
    coarse_scores: dict[int, float] = field(default_factory=dict)
    early_fine: EarlyFineFilter | None = None
    encoding: asyncio.Task[None] | None = None
    scores: dict[int, float] = field(default_factory=dict)
    reference: Track | None = None
    reference_score: float | None = None
    reference_view: str | None = None
    marks_view: str | None = None
    ste: list[Track] = field(default_factory=list)
    secondary: list[Track] = field(default_factory=list)
    mge: list[Track] = field(default_factory=list)
    mask_sets: dict[str, list[MaskedFrame]] = field(default_factory=dict)
    clouds: dict[str, ReconstructResponse] = field(default_factory=dict)
    bbox: BBoxResponse | None = None
    fallbacks: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.threshold = self.request.options.threshold
        self._records = {f.index: f for f in self.scene.frames}

    @property
    def options(self) -> GroundOptions:
        return self.request.options

    @property
    def schedule(self) -> Schedule:
        """The job's call pattern: ours, or the authors' for benchmarks (pipeline/schedule.py)."""
        return SCHEDULES[self.options.schedule]

    def record(self, frame: int) -> FrameRecord:
        return self._records[frame]

    def color(self, frame: int) -> str:
        return self._records[frame].color

    def frame_image(self, frame: int) -> FrameImage:
        """The frame's colour image as the VLM endpoints take it (no box drawn)."""
        return FrameImage(frame=frame, image=self.color(frame))

    @property
    def collected(self) -> list[Track]:
        """Frames collected by semantic expansion (reference, STE, secondary view), in frame order, unique."""
        seen: dict[int, Track] = {}
        for track in [*([self.reference] if self.reference else []), *self.ste, *self.secondary]:
            seen.setdefault(track.frame, track)
        return [seen[f] for f in sorted(seen)]

    def ladder(self) -> list[float]:
        """Thresholds to try for the coarse filter: the initial one, then every lower step of the ladder."""
        start = self.options.threshold
        return [start, *sorted({t for t in self.options.threshold_steps if t < start}, reverse=True)]


__all__ = ["EarlyFineFilter", "PipelineState", "Track"]
