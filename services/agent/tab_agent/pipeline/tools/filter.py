"""Frame selection (the skill's steps 2-5): index the scene's frames, the coarse filter (the segmenter or detector
finds the target class), the fine filter (the VLM checks the scene feature) and scoring and ranking.

`segments` is the job's cached text segmentation: the coarse filter fills the cache and every later tool that needs
the target class's instances in a frame (reference view, temporal and geometric expansion) reads it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from tab_agent.pipeline.context import PipelineFailure
from tab_agent.pipeline.endpoints import VISION_DETECT, VISION_SEGMENT, VLM_SCENE_FILTER, VLM_SCORE
from tab_agent.pipeline.registry import NoArgs, ToolUsageError
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.schedule import EARLY_FINE_STRIDE
from tab_agent.pipeline.state import EarlyFineFilter
from tab_agent.pipeline.tools.frames import first_coarse_request, job_frames, nearest_first, start_encode_ahead
from tab_agent.pipeline.tools.parse import parsed_query
from tab_schemas.common import StrictModel
from tab_schemas.vision import DetectRequest, DetectResponse, FrameInstances, SegmentRequest, SegmentResponse
from tab_schemas.vlm import SceneFilterRequest, SceneFilterResponse, ScoreRequest, ScoreResponse


async def segments(run: Run, frames: Sequence[int], threshold: float, *, presence_only: bool = False
                   ) -> dict[int, FrameInstances]:
    """Text-prompted instances of the target class per frame (with masks unless `presence_only`).

    Our schedule segments each frame once per job, all missing frames in one request; the authors' recomputes
    every time, one frame per request (`Schedule.cache`, `Schedule.frames_per_request`).
    """
    schedule = run.state.schedule
    prompt = parsed_query(run).target_class
    key = (prompt, threshold, presence_only)
    cache = run.state.segments.setdefault(key, {}) if schedule.cache else {}
    missing = [f for f in dict.fromkeys(frames) if f not in cache]
    for chunk in schedule.chunks(missing) if missing else []:
        body = SegmentRequest(scene_id=run.state.scene.scene_id, frames=chunk, prompt=prompt, threshold=threshold,
                              presence_only=presence_only, use_cache=schedule.cache)
        out = await run.meter.call("vision", VISION_SEGMENT, body, SegmentResponse)
        cache.update({r.frame: r for r in out.results})
    return {f: cache[f] for f in frames}


class FramesOut(StrictModel):
    frames: str = Field(description="Handle of the frame set this tool produced; pass it to later tools.")
    count: int
    first: int | None = None
    last: int | None = None


async def read_image_files(run: Run, _: NoArgs) -> FramesOut:
    state = run.state
    frames = job_frames(state)
    if not frames:
        raise PipelineFailure("no_valid_frames", "the scene has no valid posed frame")
    state.frames = frames
    state.frame_sets["all"] = frames
    return FramesOut(frames="all", count=len(frames), first=frames[0], last=frames[-1])


class ObjectFilterArgs(StrictModel):
    threshold: float = Field(default=0.5, gt=0, le=1, description="Score threshold of the detector/segmenter.")


class ObjectFilterOut(FramesOut):
    threshold: float
    lower_thresholds_left: list[float] = Field(default_factory=list)


async def object_filter(run: Run, args: ObjectFilterArgs) -> ObjectFilterOut:
    state = run.state
    if not state.frames:
        raise ToolUsageError("missing_prerequisite", "call read_image_files first")
    if state.coarse_attempts and state.coarse_attempts[-1][1] == 0 and args.threshold < state.coarse_attempts[-1][0]:
        run.fallback(f"coarse_threshold_lowered:{state.coarse_attempts[-1][0]}->{args.threshold}")
    probe = state.schedule.coarse_probe(state.frames)
    if state.early_fine is not None:  # judgments started for an earlier threshold's coarse set
        state.early_fine.cancel()
        state.early_fine = None
    if state.options.coarse == "detect":
        found = await _detect(run, probe, args.threshold)
    else:
        found = await _coarse_segments(run, probe, args.threshold)
    kept = [f for f in probe if found[f].instances]
    state.coarse_attempts.append((args.threshold, len(kept)))
    state.threshold = args.threshold
    state.frame_sets["coarse"] = kept
    state.frame_sets["unprobed"] = _between_kept(state.frames, set(probe), set(kept))
    state.coarse_scores = {f: _view_score(found[f]) for f in kept}
    left = [t for t in state.ladder() if t < args.threshold]
    return ObjectFilterOut(frames="coarse", count=len(kept), threshold=args.threshold,
                           first=kept[0] if kept else None, last=kept[-1] if kept else None,
                           lower_thresholds_left=left)


async def _coarse_segments(run: Run, probe: list[int], threshold: float) -> dict[int, FrameInstances]:
    """The coarse filter's segmentation; with `Schedule.early_fine_filter`, in two requests (every
    `EARLY_FINE_STRIDE`-th probed frame, then the rest), the fine filter's VLM judgments of the first part's picks
    running on the VLM server while the segmenter works on the rest. The fine filter then reads those judgments
    (`vlm_filter`)."""
    schedule, state = run.state.schedule, run.state
    presence = schedule.coarse_presence_only
    part = first_coarse_request(schedule, probe)
    if len(part) == len(probe):
        return await segments(run, probe, threshold, presence_only=presence)
    first = await segments(run, part, threshold, presence_only=presence)
    kept = [f for f in part if first[f].instances]
    if kept:
        picked = spread_pick(kept, {f: _view_score(first[f]) for f in kept}, schedule.fine_filter_cap(state.options))
        state.early_fine = EarlyFineFilter(threshold, picked, run.meter.background(_scene_filter(run, picked)))
    rest = [f for i, f in enumerate(probe) if i % EARLY_FINE_STRIDE]
    return {**first, **await segments(run, rest, threshold, presence_only=presence)}


def _between_kept(frames: list[int], probed: set[int], kept: set[int]) -> list[int]:
    """Frames the coarse filter did not probe whose neighbour in the job's order it kept: where the target class
    may show (a frame between two probed frames without it most likely shows none either)."""
    return [f for i, f in enumerate(frames) if f not in probed
            and any(0 <= j < len(frames) and frames[j] in kept for j in (i - 1, i + 1))]


def _view_score(found: FrameInstances) -> float:
    """Best instance score, then size: larger, confident views first when capping the VLM's frames."""
    best = max(found.instances, key=lambda i: (i.score, i.area))
    return best.score + min(best.area, 10**6) * 1e-9


async def _detect(run: Run, frames: list[int], threshold: float) -> dict[int, FrameInstances]:
    body = DetectRequest(scene_id=run.state.scene.scene_id, frames=frames, prompt=parsed_query(run).target_class,
                         threshold=threshold)
    out = await run.meter.call("vision", VISION_DETECT, body, DetectResponse)
    return {r.frame: r for r in out.results}


def spread_pick(frames: list[int], score: dict[int, float], cap: int | None) -> list[int]:
    """At most `cap` frames (None: all): the best-scoring frame of each of `cap` equal temporal chunks."""
    if cap is None or len(frames) <= cap:
        return list(frames)
    chunks = np.array_split(np.asarray(frames), cap)
    return sorted(int(max(c.tolist(), key=lambda f: (score.get(f, 0.0), -f))) for c in chunks if len(c))


class VlmFilterArgs(StrictModel):
    frames: str = Field(default="coarse", description="Frame-set handle to verify (the coarse filter's output).")


async def vlm_filter(run: Run, args: VlmFilterArgs) -> FramesOut:
    """Ours: at most `vlm_filter_max_frames` frames spread over time, judged in one request (the VLM service
    runs its frames concurrently). The authors judge every coarse frame, one request each
    (docs/reference-code.md#tools, tool 4)."""
    state = run.state
    cap = state.schedule.fine_filter_cap(state.options)
    source = frame_set(run, args.frames)
    early, state.early_fine = state.early_fine, None
    if early is not None and (args.frames != "coarse" or early.threshold != state.threshold):
        early.cancel()
        early = None
    if early is None:
        picked = spread_pick(source, state.coarse_scores, cap)
        _encode_unprobed(run, picked)
        kept = await _scene_filter(run, picked)
    else:
        # the judgments started during the coarse filter; fewer picks than the cap (a class seen in few frames)
        # are topped up from the rest of the coarse frames
        chosen = set(early.frames)
        room = None if cap is None else cap - len(early.frames)
        top_up = [] if room == 0 else spread_pick([f for f in source if f not in chosen], state.coarse_scores, room)
        picked = sorted([*early.frames, *top_up])
        _encode_unprobed(run, picked)
        kept = sorted([*await early.task, *(await _scene_filter(run, top_up) if top_up else [])])
    if not kept:
        run.fallback("fine_filter_empty:reverted_to_coarse")
        kept = picked
    state.frame_sets["fine"] = sorted(kept)
    return FramesOut(frames="fine", count=len(kept), first=min(kept), last=max(kept))


def _encode_unprobed(run: Run, picks: list[int]) -> None:
    """While the VLM judges and scores, the segmenter encodes the unprobed frames next to the coarse filter's,
    nearest to the picks first (where the reference view will be): STE and MGE segment them later."""
    state = run.state
    start_encode_ahead(run, nearest_first(state.frame_sets.get("unprobed", []), picks, state.frames))


async def _scene_filter(run: Run, frames: list[int]) -> list[int]:
    """The frames the VLM says match the query's scene feature (the schedule's requests, in order)."""
    state = run.state
    results = []
    for chunk in state.schedule.chunks(frames):
        body = SceneFilterRequest(query=state.request.query, parsed=parsed_query(run),
                                  frames=[state.frame_image(f) for f in chunk], layout=state.schedule.prompt_layout)
        results += (await run.meter.call("vlm", VLM_SCENE_FILTER, body, SceneFilterResponse)).results
    return [r.frame for r in results if r.status == "ok" and r.answer]


class VlmScoreArgs(StrictModel):
    frames: str = Field(default="fine", description="Frame-set handle to score (the fine filter's output).")


class RankedFrame(StrictModel):
    frame: int
    score: float


class ScoreOut(StrictModel):
    frames: str
    count: int
    top: list[RankedFrame] = Field(description="Best frames with their 0-5 scores, best first.")


async def vlm_score(run: Run, args: VlmScoreArgs) -> ScoreOut:
    """Every fine-filtered frame scored: in one request (ours), or one request per frame (the authors; notes
    1.3, tool 5: V calls)."""
    state = run.state
    source = frame_set(run, args.frames)
    results = []
    for chunk in state.schedule.chunks(source):
        body = ScoreRequest(query=state.request.query, parsed=parsed_query(run),
                            frames=[state.frame_image(f) for f in chunk], layout=state.schedule.prompt_layout)
        results += (await run.meter.call("vlm", VLM_SCORE, body, ScoreResponse)).results
    state.scores = {r.frame: (r.score or 0.0) if r.status == "ok" else 0.0 for r in results}
    ranked = sorted(source, key=lambda f: (-state.scores.get(f, 0.0), -state.coarse_scores.get(f, 0.0), f))
    state.frame_sets["ranked"] = ranked
    return ScoreOut(frames="ranked", count=len(ranked),
                    top=[RankedFrame(frame=f, score=state.scores.get(f, 0.0)) for f in ranked[:5]])


def frame_set(run: Run, handle: str) -> list[int]:
    sets = run.state.frame_sets
    if handle not in sets:
        raise ToolUsageError("unknown_handle", f"no frame set {handle!r}; known: {', '.join(sets) or 'none'}")
    if not sets[handle]:
        raise ToolUsageError("empty_frame_set", f"frame set {handle!r} is empty")
    return sets[handle]


__all__ = [
    "FramesOut",
    "ObjectFilterArgs",
    "ObjectFilterOut",
    "RankedFrame",
    "ScoreOut",
    "VlmFilterArgs",
    "VlmScoreArgs",
    "frame_set",
    "object_filter",
    "read_image_files",
    "segments",
    "spread_pick",
    "vlm_filter",
    "vlm_score",
]
