"""Contract of the agent's public API: grounding jobs, their state, events and results."""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, model_validator

from tab_schemas.common import ArtifactRef, ErrorBody, ModelAccounting, SceneId, StrictModel, Vec3
from tab_schemas.geometry import AABB, OBB
from tab_schemas.vlm import ParsedQuery, Query


class GroundOptions(StrictModel):
    """Per-request switches; defaults reproduce the paper's full method (ablation row d)."""

    planner: Literal["skill", "react"] = Field(
        default="skill", description="'skill': the fixed tool order; 'react': an LLM plans each step.",
        examples=["skill"],
    )
    ste: bool = Field(default=True, description="Semantic Temporal Expansion on/off.", examples=[True])
    mge: bool = Field(default=True, description="Multi-View Geometric Expansion on/off.", examples=[True])
    secondary_view: bool = Field(
        default=False, description="The reference code's secondary-view expansion.", examples=[False]
    )
    cross_view_check: bool = Field(
        default=False,
        description="Beyond the paper: also name the target in the next two ranked views, and take their object "
        "when both agree in 3D and the reference view's choice lies apart from them (docs/evaluation.md).",
        examples=[False],
    )
    coarse: Literal["segment", "detect"] = Field(
        default="segment", description="Coarse filter model kind.", examples=["segment"]
    )
    threshold: float = Field(
        default=0.5, ge=0.05, le=1.0, description="Initial segmenter score threshold.", examples=[0.5]
    )
    threshold_steps: list[float] = Field(
        default_factory=lambda: [0.5, 0.4, 0.3, 0.2], max_length=20,
        description="Relaxation ladder when no frame passes (each rung may re-run the coarse filter: at most 20).",
        examples=[[0.5, 0.4, 0.3, 0.2]],
    )
    vlm_filter_max_frames: int = Field(
        default=20, ge=1, le=300, description="Frames sent to fine filter.", examples=[20]
    )
    ste_max_frames: int = Field(
        default=32, ge=0, le=300, description="STE budget, split over both directions.", examples=[32]
    )
    mge_max_frames: int = Field(
        default=32, ge=0, le=300, description="MGE budget: new frames the geometric expansion may add.", examples=[32]
    )
    max_frames: int | None = Field(
        default=None, ge=1, le=2000, description="Subsample the scene's frames.", examples=[300]
    )
    max_steps: int = Field(default=20, ge=1, le=50, description="ReAct step bound.", examples=[20])
    schedule: Literal["ours", "authors"] = Field(
        default="ours",
        description="'authors' imitates the reference code's call pattern for benchmarks: one frame per request, "
        "sequential, nothing cached (tab_agent.pipeline.schedule).",
        examples=["ours"],
    )
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="Seed of every random choice (numpy's range).",
                      examples=[0])

    @model_validator(mode="after")
    def _ladder(self) -> GroundOptions:
        if any(not 0 < t <= 1 for t in self.threshold_steps):
            raise ValueError("threshold_steps must lie in (0, 1]")
        return self


BenchmarkId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


class GroundRequest(StrictModel):
    """One grounding request: a sentence to locate in a registered scene."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"scene_id": "scene0050_00", "query": "the brown chair next to the desk",
                                         "options": {"planner": "skill"}, "object_id": "12", "ann_id": "0"}]},
    )

    scene_id: SceneId = Field(description="A scene registered through POST /v1/scenes.")
    query: Query = Field(
        description="The referring expression, in English: the target object and how to tell it apart.",
        examples=["the brown chair next to the desk"],
    )
    options: GroundOptions = Field(
        default_factory=GroundOptions, description="Method switches; omit for the paper's full method.",
        examples=[{"planner": "skill", "ste": True, "mge": True}],
    )
    object_id: BenchmarkId | None = Field(
        default=None, description="Benchmark object id (ScanRefer `object_id`), echoed in the ScanRefer export.",
        examples=["12"],
    )
    ann_id: BenchmarkId | None = Field(
        default=None, description="Benchmark annotation id (ScanRefer `ann_id`), echoed in the ScanRefer export.",
        examples=["0"],
    )


class JobStatus(StrEnum):
    """Life cycle of a grounding job."""

    #: accepted, waiting for a worker
    queued = "queued"
    #: a worker is running it
    running = "running"
    #: finished with a box
    succeeded = "succeeded"
    #: finished without a box; `error` says why
    failed = "failed"
    #: cancelled by POST /v1/jobs/{id}/cancel
    cancelled = "cancelled"


ACTIVE_STATUSES = frozenset({JobStatus.queued, JobStatus.running})
TERMINAL_STATUSES = frozenset({JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled})


class JobLinks(StrictModel):
    """URLs (relative to the API's base URL) of everything the API serves about one job."""

    job: str = Field(description="This job's state.", examples=["/v1/jobs/3f2a"])
    events: str = Field(description="Its server-sent events.")
    cancel: str = Field(description="POST here to cancel it.")
    artifacts: str = Field(description="The list of files it wrote.")
    viewer: str = Field(description="The job page in a browser.")
    exports: dict[str, str] = Field(
        default_factory=dict, description="Outputs to take elsewhere (finished jobs with a box): coloured target "
        "cloud PLY, box mesh PLY, ScanRefer prediction JSON.",
    )
    result_artifacts: dict[str, str] = Field(
        default_factory=dict, description="`result.artifacts` as download URLs (those inside the job's folder).",
    )


class GroundAccepted(StrictModel):
    job_id: str
    status: JobStatus
    status_url: str
    events_url: str
    links: JobLinks | None = None


class JobAccounting(StrictModel):
    """What one job's tool-service calls cost, kept by one accountant (the pipeline's `Meter`) and shown the same
    in the job's live view (GET /v1/jobs/{id} while it runs) and in its result.

    A *request* is one answered POST to a tool service (its HTTP retries are not requests); a *model call* is one
    invocation of a model behind it (a batched VLM request of 13 frames is one request and 13 model calls; a
    vision request answered from the cache is one request and no model call).
    """

    vlm: ModelAccounting = Field(default_factory=ModelAccounting, description="Summed usage the vlm-proxy "
                                 "reported; `vlm.retries` are its parse retries (a model asked again after an "
                                 "unreadable reply), which are also model calls.")
    vision: ModelAccounting = Field(default_factory=ModelAccounting, description="Summed usage the vision "
                                    "service reported (`frames` processed, `cache_hits` of them from its cache).")
    geometry_calls: int = Field(default=0, description="Answered geometry requests (no model runs there).")
    planner_calls: int = Field(default=0, description="Model calls of the ReAct controller (vlm.chat).")
    by_kind: dict[str, int] = Field(default_factory=dict, description="Model calls per endpoint, e.g. "
                                    "'vlm.score': 13; endpoints that run no model (marks, geometry) count requests.")
    requests_by_kind: dict[str, int] = Field(default_factory=dict, description="Answered requests per endpoint, "
                                             "HTTP retries not counted, e.g. 'vlm.score': 1.")
    http_retries: int = Field(default=0, description="Extra HTTP attempts the agent's client made (another "
                              "replica, after a 429/5xx or a dropped connection); never model calls.")
    parse_retries: int = Field(default=0, description="Model calls the services repeated because a reply could "
                               "not be parsed (the sum of `vlm.retries` and `vision.retries`).")
    critical_path_rounds: int = Field(default=0, description="Sequential model rounds: concurrent calls count once.")
    model_busy_s: float = Field(default=0.0, description="Seconds the models spent on the job's requests, as the "
                                "services report them (sum over requests).")
    critical_path_s: float = Field(default=0.0, description="Model-busy seconds on the job's critical path: "
                                   "sequential requests add, concurrent ones (one round) count their longest.")


class SnappedBox(StrictModel):
    """The scene's proposal that best matches the reconstructed box (IoU > 0.25), for users who prefer it."""

    proposal_id: int
    label: str | None = None
    score: float | None = None
    box: list[float] = Field(min_length=6, max_length=6, description="[cx, cy, cz, dx, dy, dz], aligned frame.")
    iou: float = Field(ge=0, le=1, description="IoU with the reconstructed `aabb`.")


class GroundResult(StrictModel):
    aabb: AABB
    obb: OBB | None
    confidence: float = Field(ge=0, le=1)
    num_points: int
    parsed_query: ParsedQuery | None
    reference_frame: int | None
    mark_id: int | None
    ste_frames: list[int]
    mge_frames: list[int]
    threshold_used: float
    fallbacks: list[str] = Field(default_factory=list, description="Fallbacks taken, in order.")
    artifacts: dict[str, ArtifactRef] = Field(default_factory=dict)
    planner: Literal["skill", "react"] = "skill"
    stages_run: list[str] = Field(default_factory=list, description="Tools run, in order (from the trace).")
    timings: dict[str, float] = Field(default_factory=dict, description="Wall seconds per stage.")
    accounting: JobAccounting = Field(default_factory=JobAccounting)
    wall_s: float = Field(default=0.0, ge=0, description="Wall seconds of the pipeline run.")
    snapped_box: SnappedBox | None = Field(
        default=None, description="Best-matching proposal of the scene's proposals file; None without one or match."
    )


class JobPublic(StrictModel):
    job_id: str
    scene_id: SceneId
    query: str
    options: GroundOptions
    status: JobStatus
    stage: str | None = None
    progress: float = Field(default=0.0, ge=0, le=1)
    attempts: int = 0
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    result: GroundResult | None = None
    error: ErrorBody | None = None
    timings: dict[str, float] = Field(default_factory=dict, description="Seconds per stage.")
    accounting: JobAccounting = Field(default_factory=JobAccounting)
    object_id: BenchmarkId | None = None
    ann_id: BenchmarkId | None = None
    links: JobLinks | None = Field(default=None, description="Filled in by the API on every answer.")


class JobList(StrictModel):
    data: list[JobPublic]
    count: int
    next_cursor: str | None = None


class JobEvent(StrictModel):
    """One entry of a job's event stream (SSE `event:` is `type`, `id:` is `id`)."""

    id: str = Field(description="Redis stream id; replay from any id.")
    type: Literal["status", "stage", "progress", "step", "result", "error"]
    ts: datetime
    stage: str | None = None
    message: str | None = None
    data: dict[str, Any] = Field(default_factory=dict)


class JobArtifact(StrictModel):
    """One file under `jobs/<job_id>/`, downloadable at `/v1/jobs/{id}/artifacts/{name}`."""

    name: str = Field(description="Path inside the job's folder, '/'-separated.")
    size_bytes: int = Field(ge=0)


class JobArtifactList(StrictModel):
    data: list[JobArtifact]
    count: int


class ScanReferPrediction(StrictModel):
    """One entry of a ScanRefer benchmark submission: the box as its 8 corners, keyed by scene, object, annotation."""

    scene_id: str
    object_id: str | None
    ann_id: str | None
    bbox: list[Vec3] = Field(min_length=8, max_length=8, description="The 8 corners, aligned frame, metres.")


__all__ = [
    "ACTIVE_STATUSES",
    "TERMINAL_STATUSES",
    "BenchmarkId",
    "GroundAccepted",
    "GroundOptions",
    "GroundRequest",
    "GroundResult",
    "JobAccounting",
    "JobArtifact",
    "JobArtifactList",
    "JobEvent",
    "JobLinks",
    "JobList",
    "JobPublic",
    "JobStatus",
    "ScanReferPrediction",
    "SnappedBox",
]
