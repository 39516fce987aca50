"""Multi-View Geometric Expansion (MGE, the skill's step 11): project the preliminary cloud into the coarse-filter
frames not yet collected, keep those where it is visible (depth z-buffer test) and segment the target there with
point prompts, so the final build sees views that semantic tracking missed.

Names: the paper calls this step MGE and everything in the pipeline does too (the option, the stage, the frame
set, `PipelineState.mge`, the fallbacks). Its tool keeps the name of the paper's tool table, `centroid_complete`,
because that is what the ReAct planner's skill calls it; the geometry service's endpoint it calls is
/v1/centroid-complete. `cloud_support` (how much of a cloud a frame's mask covers) also serves the temporal
expansion's off-target check.
"""

from __future__ import annotations

from collections.abc import Sequence

from pydantic import Field

from tab_agent.pipeline.boxes import box_holds
from tab_agent.pipeline.endpoints import GEOMETRY_CENTROID, VISION_SEGMENT_POINTS
from tab_agent.pipeline.registry import ToolUsageError
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.state import Track
from tab_agent.pipeline.tools.filter import segments
from tab_scenes.boxes import iou_xyxy
from tab_schemas.common import StrictModel
from tab_schemas.geometry import (
    CentroidCompleteRequest,
    CentroidCompleteResponse,
    FrameVisibility,
    MaskedFrame,
    ReconstructResponse,
    VisibilityOptions,
)
from tab_schemas.vision import FrameInstances, Instance, PointPrompt, SegmentPointsRequest, SegmentPointsResponse

#: Point-prompted frames per job at most: 300 coarse frames + 30 keeps a job within the 330 frame-prompt pairs of
#: docs/reference-code.md#our-budget.
MGE_MAX_POINT_PROMPTS = 30
#: Box IoU with a target-class instance that a point-prompted mask needs to be kept.
MGE_CLASS_IOU = 0.5
#: Share of a cloud's visible anchors a frame's mask must cover to count as the same object (geometry's
#: `mask_support`); a neighbour's mask covers few of them even where the two boxes overlap in the image.
MIN_MASK_SUPPORT = 0.5


class MgeArgs(StrictModel):
    cloud: str = Field(default="prelim", description="Preliminary cloud handle (reconstruct_point_cloud's output).")
    max_frames: int | None = Field(default=None, ge=0, le=300, description="Cap on new frames (default: 32).")


class MgeOut(StrictModel):
    masks: str
    count: int = Field(description="New frames found by the geometric expansion.")
    frames: list[int]
    tested: int


async def centroid_complete(run: Run, args: MgeArgs) -> MgeOut:
    state = run.state
    prelim = state.clouds.get(args.cloud)
    if prelim is None or "candidates" not in state.mask_sets:
        raise ToolUsageError("missing_prerequisite", "call reconstruct_point_cloud on 'candidates' first")
    cap = state.options.mge_max_frames if args.max_frames is None else args.max_frames
    have = {t.frame for t in state.collected}
    state.mge = await _geometric_expansion(run, prelim, have, cap) if cap > 0 else []
    if not state.mge:
        run.fallback("mge_found_nothing:using_ste_frames")
    state.mask_sets["final"] = sorted(
        [*state.mask_sets["candidates"], *(MaskedFrame(frame=t.frame, mask=t.mask) for t in state.mge if t.mask)],
        key=lambda m: m.frame,
    )
    state.frame_sets["mge"] = [t.frame for t in state.mge]
    return MgeOut(masks="final", count=len(state.mge), frames=[t.frame for t in state.mge],
                  tested=len([f for f in state.frame_sets.get("coarse", []) if f not in have]))


async def _geometric_expansion(run: Run, prelim: ReconstructResponse, have: set[int], cap: int) -> list[Track]:
    """Visible coarse-filter frames (geometry's visibility test), then the target's mask at the projected prompts.

    Every candidate frame was text-segmented by the coarse filter (cached): frames where no target-class instance
    holds the prompts (the target is hidden or missed there) get no point prompt, at most MGE_MAX_POINT_PROMPTS
    do (so a job stays within N + 30 segmented frame-prompt pairs), and a point mask that is not one of the
    frame's target-class instances (the prompt hit an occluder or a neighbour) is dropped.
    """
    state = run.state
    if prelim.status != "ok" or prelim.cloud is None or prelim.stats.centroid is None:
        run.fallback("mge_skipped:invalid_preliminary_cloud")
        return []
    # the coarse filter's frames and the unprobed frames next to them (`Schedule.coarse_probe_frames`),
    # segmented below only if chosen
    candidates = {*state.frame_sets.get("coarse", []), *state.frame_sets.get("unprobed", [])}
    pool = sorted(f for f in candidates if f not in have)
    if not pool:
        return []
    cap = state.schedule.mge_cap(cap, len(pool))
    resp = await run.meter.call("geometry", GEOMETRY_CENTROID, CentroidCompleteRequest(
        scene_id=state.scene.scene_id, cloud=prelim.cloud, frames=pool, prefer_new=sorted(have),
        options=VisibilityOptions(max_frames=min(cap, 2000), seed=state.options.seed)), CentroidCompleteResponse)
    if resp.status != "ok":
        run.fallback(f"mge_skipped:invalid_centroid:{resp.reason}")
        return []
    by_frame = {fv.frame: fv for fv in resp.frames}
    chosen = [f for f in resp.selected if f not in have and by_frame.get(f) and by_frame[f].prompts][:cap]
    known = await segments(run, chosen, state.threshold)  # ours: coarse frames, cached; authors: SAM3 again
    if not state.schedule.mge_capped_point_prompts:
        return _text_masks(known, chosen, by_frame)
    chosen = [f for f in chosen if _instances_at(known[f], by_frame[f].prompts)][:MGE_MAX_POINT_PROMPTS]
    if not chosen:
        return []
    body = SegmentPointsRequest(scene_id=state.scene.scene_id,
                                prompts=[PointPrompt(frame=f, points=by_frame[f].prompts) for f in chosen])
    out = await run.meter.call("vision", VISION_SEGMENT_POINTS, body, SegmentPointsResponse)
    tracks = [Track(frame=m.frame, box_xyxy=list(m.box_xyxy), mask=m.mask, instance_id=-1)
              for m in sorted(out.results, key=lambda m: m.frame)
              if m.mask is not None and m.box_xyxy is not None and _is_class_instance(known[m.frame], m.box_xyxy)]
    if not tracks:
        return []
    # a prompt that lands on a touching neighbour yields the neighbour's whole mask: keep the masks that cover
    # the preliminary cloud where it projects, not just the prompt they were asked for
    support = await cloud_support(run, prelim.cloud, tracks)
    return [t for t in tracks if (fv := support.get(t.frame)) is None or not can_judge(fv) or on_target(t, fv)]


async def cloud_support(run: Run, cloud: str, tracks: list[Track]) -> dict[int, FrameVisibility]:
    """Geometry's visibility of `cloud` in the tracks' frames, with how much of it each track's mask covers."""
    frames = [t.frame for t in tracks]
    resp = await run.meter.call("geometry", GEOMETRY_CENTROID, CentroidCompleteRequest(
        scene_id=run.state.scene.scene_id, cloud=cloud, frames=frames,
        masks=[MaskedFrame(frame=t.frame, mask=t.mask) for t in tracks if t.mask],
        options=VisibilityOptions(max_frames=len(frames), seed=run.state.options.seed)), CentroidCompleteResponse)
    return {fv.frame: fv for fv in resp.frames}


def can_judge(fv: FrameVisibility) -> bool:
    """Whether the frame sees enough of the cloud to judge a mask there: some anchor passed the depth test (even
    with the centre out of view), or, without a scored mask, the frame counts as visible."""
    return fv.mask_support is not None or (fv.visible and bool(fv.prompts))


def on_target(track: Track, fv: FrameVisibility) -> bool:
    """The track's mask covers the projected object (its box holds the prompts where no mask was scored)."""
    if fv.mask_support is not None:
        return fv.mask_support >= MIN_MASK_SUPPORT
    return box_holds(track.box_xyxy, fv.prompts)


def _text_masks(known: dict[int, FrameInstances], chosen: list[int], by_frame: dict[int, FrameVisibility]
                ) -> list[Track]:
    """The reference's mask choice from text-prompted instances (docs/reference-code.md#geometric-expansion): the
    only instance, else one that holds the projected prompts; a frame with neither is skipped."""
    tracks: list[Track] = []
    for f in chosen:
        found = known[f].instances
        hits = found if len(found) == 1 else _instances_at(known[f], by_frame[f].prompts)
        if hits and hits[0].mask:
            tracks.append(Track(frame=f, box_xyxy=list(hits[0].box_xyxy), mask=hits[0].mask, instance_id=hits[0].id))
    return tracks


def _instances_at(found: FrameInstances, prompts: Sequence[Sequence[float]]) -> list[Instance]:
    """Target-class instances whose box holds at least half of the point prompts (the projected target)."""
    return [i for i in found.instances if box_holds(i.box_xyxy, prompts)]


def _is_class_instance(found: FrameInstances, box: Sequence[float]) -> bool:
    """A point-prompted mask is kept only if it is one of the frame's target-class instances: a prompt that
    lands on an occluder or a neighbour yields another object's mask, which would pull the box away."""
    return any(iou_xyxy(box, i.box_xyxy) >= MGE_CLASS_IOU for i in found.instances)


__all__ = [
    "MGE_CLASS_IOU",
    "MGE_MAX_POINT_PROMPTS",
    "MIN_MASK_SUPPORT",
    "MgeArgs",
    "MgeOut",
    "can_judge",
    "centroid_complete",
    "cloud_support",
    "on_target",
]
