"""Semantic Temporal Expansion (STE, the skill's step 8): from the reference view, forward then backward, the VLM
verifies each adjacent frame against the growing clip of boxed target views (the paper's Algorithm 1).

The walk (`expand_direction`, a plain algorithm) verifies speculatively, in small windows. The sequential rule
walks one direction frame by frame: verify frame t against the clip collected so far; on YES append it and go on;
stop at the first NO, at a frame where the target has no instance, or at the budget. Here a window of `w` frames
is prepared at once (instances associated, target images rendered) and verified concurrently, frame t+k against
clip + {t+1..t+k-1}: exactly the clip the sequential rule would show it if those frames were accepted. The accepted
prefix up to the first NO is therefore the sequential rule's result; the only cost is at most w-1 wasted
verifications per direction. Our schedule departs from that on purpose (`Schedule.ste_shared_window_clip`): every
frame of a window is shown the clip as the window opened, so the window's prompts share one prefix. The window's
first frame is verified alone and the others after it: two requests that start together with a new prefix both
compute it (vLLM caches a block once its prefill is done), while the later ones find it cached and prefill only
their own image, and they are not sent at all when the first answer is NO. The clip still holds the reference view
and the latest accepted frames.

While a window is verified, our schedule already prepares the next one from the window's last candidate
(`Schedule.ste_prepare_ahead`: segmentation, mark choices, target images); the walk uses it only when the whole
window is accepted, which is the only case in which it goes on from that candidate.

The window starts at `START_WINDOW` frames and doubles after every fully accepted window, up to `w`: model
capacity is shared by the calls in flight, so a wasted verification costs model time (with the shared clip, its own
image's prefill and decode), and a direction that stops early (most do, at an occlusion or the end of the object's
visibility) should not have speculated far ahead.

The target's instance in the next frame is found by box overlap with the previous one where that is unambiguous
(`associate`, `is_clear_association`), else by the VLM's mark choice; `expand_from_secondary_view` runs the same
expansion from a distant high-scoring view (the reference code's extra step).
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

from pydantic import Field

from tab_agent.pipeline.endpoints import VLM_VERIFY_TRACK
from tab_agent.pipeline.registry import NoArgs, ToolUsageError
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.state import Track
from tab_agent.pipeline.tools.build import reconstruct
from tab_agent.pipeline.tools.filter import segments
from tab_agent.pipeline.tools.geometric_expansion import can_judge, cloud_support, on_target
from tab_agent.pipeline.tools.parse import parsed_query
from tab_agent.pipeline.tools.reference_view import mark_target, render_target, render_targets, track_of
from tab_scenes.boxes import iou_xyxy
from tab_schemas.common import StrictModel
from tab_schemas.geometry import MaskedFrame
from tab_schemas.vision import FrameInstances, Instance
from tab_schemas.vlm import FrameImage, VerifyTrackRequest, VerifyTrackResponse

T = TypeVar("T")
#: Frames of a direction's first speculative window (then doubling up to the schedule's window).
START_WINDOW = 2
#: Minimum box IoU with the previous frame's target for an instance to be the same target in the next frame.
MIN_ASSOCIATION_IOU = 0.1
#: Box IoU above which the best-overlapping instance is the target without asking the VLM (no rival overlaps).
CLEAR_ASSOCIATION_IOU = 0.5
#: Frames of the reference clip shown per verification: the seed view plus the most recent collected frames.
CLIP_MAX = 8

StopReason = Literal["vlm_no", "no_instance", "budget", "end_of_video", "already_collected"]
#: Prepare candidates for frames ahead of `previous`: returns one item per frame for the longest prefix whose
#: frames hold an instance of the target (association is geometric, so it is a pure local chain).
Prepare = Callable[[T, Sequence[int]], Awaitable[list[T]]]
#: Verify the candidates in order; answers for all of them, or for a prefix that ends at the first NO (a verifier
#: may stop there: the walk stops at the first NO anyway).
Verify = Callable[[list[T], list[T]], Awaitable[list[bool]]]


@dataclass
class DirectionResult(Generic[T]):
    accepted: list[T]
    stop: StopReason
    verified: int


def _span(ahead: Sequence[int], pos: int, size: int, collected: frozenset[int]) -> list[int]:
    """The next window's frames: up to `size` from `pos`, ending before the first collected frame."""
    span: list[int] = []
    for frame in ahead[pos : pos + size]:
        if frame in collected:
            break
        span.append(frame)
    return span


async def expand_direction(
    start: T,
    ahead: Sequence[int],
    clip: list[T],
    *,
    budget: int,
    window: int,
    prepare: Prepare[T],
    verify: Verify[T],
    collected: frozenset[int] = frozenset(),
    prepare_ahead: bool = False,
) -> DirectionResult[T]:
    """Walk `ahead` (frame indices, nearest first) from `start`; see the module docstring for the rule.

    With `prepare_ahead`, the next window is prepared from the current window's last candidate while the current
    window is verified; it is used only when every candidate is accepted (the only case in which the walk goes
    on from that candidate), so the result is the same, and otherwise cancelled.
    """
    accepted: list[T] = []
    verified = 0
    pos = 0
    size = min(window, START_WINDOW)
    ahead_task: asyncio.Task[list[T]] | None = None
    try:
        while len(accepted) < budget:
            if pos >= len(ahead):
                return DirectionResult(accepted, "end_of_video", verified)
            if ahead[pos] in collected:
                return DirectionResult(accepted, "already_collected", verified)
            span = _span(ahead, pos, min(size, budget - len(accepted)), collected)
            if ahead_task is not None:
                candidates, ahead_task = await ahead_task, None
            else:
                candidates = await prepare(accepted[-1] if accepted else start, span)
            if not candidates:
                return DirectionResult(accepted, "no_instance", verified)
            next_pos, next_size = pos + len(span), min(window, 2 * size)
            left = budget - len(accepted) - len(candidates)
            if prepare_ahead and len(candidates) == len(span) and left > 0 and next_pos < len(ahead):
                following = _span(ahead, next_pos, min(next_size, left), collected)
                if following:
                    ahead_task = asyncio.ensure_future(prepare(candidates[-1], following))
            answers = await verify([*clip, *accepted], candidates)
            verified += len(answers)
            for candidate, ok in zip(candidates, answers, strict=False):
                if not ok:
                    return DirectionResult(accepted, "vlm_no", verified)
                accepted.append(candidate)
            if len(answers) < len(candidates):
                raise ValueError("a verifier may stop early only at a NO")
            if len(candidates) < len(span):
                return DirectionResult(accepted, "no_instance", verified)
            pos, size = next_pos, next_size
        return DirectionResult(accepted, "budget", verified)
    finally:
        if ahead_task is not None:
            ahead_task.cancel()
            await asyncio.gather(ahead_task, return_exceptions=True)


def associate(previous: Track, frame: int, instances: FrameInstances) -> Track | None:
    """The instance of `frame` that continues `previous`: highest box IoU, at least `MIN_ASSOCIATION_IOU`.

    Adjacent frames move little, so geometric overlap identifies the instance as well as a second VLM call
    (the reference asks the VLM for a mark id again) at no model cost; `is_clear_association` says when it may
    be trusted.
    """
    best: Instance | None = None
    best_iou = MIN_ASSOCIATION_IOU
    for inst in instances.instances:
        iou = iou_xyxy(previous.box_xyxy, inst.box_xyxy)
        if iou >= best_iou:
            best, best_iou = inst, iou
    if best is None:
        return None
    return Track(frame=frame, box_xyxy=list(best.box_xyxy), mask=best.mask, instance_id=best.id)


def is_clear_association(previous: Track, instances: FrameInstances) -> bool:
    """True when box overlap alone identifies the target: it is the frame's only instance of the class, or it
    overlaps the previous box by `CLEAR_ASSOCIATION_IOU` while no other instance overlaps it at all.

    With several same-class instances and a large camera move (sparse frames) the best-overlapping box can be a
    neighbour's; those frames go to the VLM's mark selection instead.
    """
    overlaps = sorted((iou_xyxy(previous.box_xyxy, i.box_xyxy) for i in instances.instances), reverse=True)
    if len(overlaps) == 1:
        return overlaps[0] >= MIN_ASSOCIATION_IOU
    return overlaps[0] >= CLEAR_ASSOCIATION_IOU and overlaps[1] == 0.0


def clip_image(track: Track) -> FrameImage:
    if track.image is None:
        raise ValueError(f"track of frame {track.frame} has no rendered image")
    return FrameImage(frame=track.frame, image=track.image, box_xyxy=track.box_xyxy)


class ExpansionArgs(StrictModel):
    max_frames: int | None = Field(
        default=None, ge=0, le=300, description="Frame budget, split evenly over both directions (default: 32)."
    )


class ExpansionOut(StrictModel):
    frames: str
    count: int
    forward: int
    backward: int
    stops: dict[str, str] = Field(description="Why each direction stopped.")
    verified: int = Field(description="VLM verifications made.")
    off_target: list[int] = Field(
        default_factory=list, description="Accepted frames dropped because their instance is not where the "
        "reference view's target projects (the track moved to a neighbouring instance)."
    )


async def vlm_frame_expansion(run: Run, args: ExpansionArgs) -> ExpansionOut:
    state = run.state
    if state.reference is None or state.reference.image is None:
        raise ToolUsageError("missing_prerequisite", "call segment_target_in_reference first")
    budget = state.options.ste_max_frames if args.max_frames is None else args.max_frames
    fwd, bwd = await _expand_from(run, state.reference, budget // 2, frozenset({state.reference.frame}))
    accepted = sorted([*fwd.accepted, *bwd.accepted], key=lambda t: t.frame)
    off = await _off_target(run, state.reference, accepted) if state.schedule.off_target_check else set()
    state.ste = [t for t in accepted if t.frame not in off]
    state.frame_sets["ste"] = [t.frame for t in state.collected]
    return ExpansionOut(frames="ste", count=len(state.ste), forward=len(fwd.accepted), backward=len(bwd.accepted),
                        stops={"forward": fwd.stop, "backward": bwd.stop}, verified=fwd.verified + bwd.verified,
                        off_target=sorted(off))


async def _off_target(run: Run, reference: Track, tracks: list[Track]) -> set[int]:
    """Frames of `tracks` whose box misses the reference view's target where geometry projects it (visible there).

    Temporal expansion is semantic: one wrong box association or VLM answer moves the track to a neighbouring
    instance (chairs round a table), and every later frame follows it, so the fused cloud spans two objects (the
    ablation measured the full method 0.33 IoU below MGE alone on such queries). The reference mask alone,
    back-projected and projected into the tracked frames, catches that with one reconstruct and one visibility
    call, no model call: a track whose mask covers under half of the reference cloud's visible anchors is
    another object (a box test missed neighbours whose boxes overlap the target's in the image).
    """
    if not tracks or reference.mask is None:
        return set()
    ref = await reconstruct(run, [MaskedFrame(frame=reference.frame, mask=reference.mask)],
                             f"{run.job_dir_ref}/reference.ply")
    if ref.status != "ok" or ref.cloud is None:
        return set()
    by_frame = await cloud_support(run, ref.cloud, tracks)
    return {t.frame for t in tracks if (fv := by_frame.get(t.frame)) is not None and can_judge(fv)
            and not on_target(t, fv)}


async def _expand_from(run: Run, seed: Track, per_direction: int, collected: frozenset[int]
                       ) -> tuple[DirectionResult[Track], DirectionResult[Track]]:
    """Forward and backward from `seed` over the job's frame order: one after the other, the backward clip holding
    the forward frames (Algorithm 1), or both at once (`Schedule.ste_directions_concurrent`)."""
    order = run.state.frames
    pos = order.index(seed.frame)
    window = run.state.schedule.ste_window

    async def prepare(previous: Track, span: Sequence[int]) -> list[Track]:
        found = await segments(run, span, run.state.threshold)
        marks = await _prefetch_marks(run, previous, span, found)
        chain: list[Track] = []
        for frame in span:
            nxt = await _continue_track(run, chain[-1] if chain else previous, frame, found[frame], marks)
            if nxt is None:
                break
            chain.append(nxt)
        return await render_targets(run, chain)

    async def verify(clip: list[Track], candidates: list[Track]) -> list[bool]:
        if not run.state.schedule.ste_shared_window_clip:
            with run.meter.round():
                return list(await asyncio.gather(*(_verify(run, [*clip, *candidates[:k]], c)
                                                   for k, c in enumerate(candidates))))
        # the window's first frame alone: its prompt puts the shared prefix (system prompt, clip) in the server's
        # prefix cache, so the others prefill only their own image; on a NO they are not needed at all
        with run.meter.round():
            first = await _verify(run, clip, candidates[0])
        if not first or len(candidates) == 1:
            return [first]
        with run.meter.round():
            rest = await asyncio.gather(*(_verify(run, clip, c) for c in candidates[1:]))
        return [first, *rest]

    def walk(ahead: Sequence[int], clip: list[Track], done: frozenset[int]) -> Awaitable[DirectionResult[Track]]:
        return expand_direction(seed, ahead, clip, budget=per_direction, window=window, prepare=prepare,
                                verify=verify, collected=done, prepare_ahead=run.state.schedule.ste_prepare_ahead)

    forward, backward = order[pos + 1:], order[:pos][::-1]
    if run.state.schedule.ste_directions_concurrent:
        # the two directions walk disjoint frames; only the backward clip's first frames differ from the
        # sequential rule's (the reference view's neighbours instead of the forward frames)
        fwd, bwd = await asyncio.gather(walk(forward, [seed], collected), walk(backward, [seed], collected))
        return fwd, bwd
    fwd = await walk(forward, [seed], collected)
    bwd = await walk(backward, [seed, *fwd.accepted], collected | {t.frame for t in fwd.accepted})
    return fwd, bwd


async def _prefetch_marks(run: Run, previous: Track, span: Sequence[int], found: dict[int, FrameInstances]
                          ) -> dict[int, int | None]:
    """The VLM's mark choice for every frame of the span that the geometric chain finds ambiguous, in one
    concurrent round: the chain walk then reads these instead of asking frame by frame (a frame the walk
    finds ambiguous only because an earlier VLM choice moved the chain is still asked there)."""
    guess, need = previous, []
    for frame in span:
        if not found[frame].instances:
            break
        if not _associates(run, guess, found[frame]):
            need.append(frame)
        guess = associate(guess, frame, found[frame]) or guess
    if not need:
        return {}
    with run.meter.round():
        picks = await asyncio.gather(*(mark_target(run, f, found[f]) for f in need))
    return {f: mark_id for f, (_, mark_id) in zip(need, picks, strict=True)}


async def _continue_track(run: Run, previous: Track, frame: int, found: FrameInstances,
                          marks: dict[int, int | None]) -> Track | None:
    """The target's instance in `frame`: by box overlap when that is unambiguous and the schedule allows it,
    else by the VLM's mark choice; None when the frame shows no instance of the target."""
    if not found.instances:
        return None
    if _associates(run, previous, found):
        return associate(previous, frame, found)
    mark_id = marks[frame] if frame in marks else (await mark_target(run, frame, found))[1]
    if mark_id is None:
        return None
    return track_of(frame, next(i for i in found.instances if i.id == mark_id))


def _associates(run: Run, previous: Track, found: FrameInstances) -> bool:
    """Whether box overlap alone identifies the target (`Schedule.geometric_association`)."""
    return run.state.schedule.geometric_association and is_clear_association(previous, found)


async def _verify(run: Run, clip: list[Track], candidate: Track) -> bool:
    shown = sorted([clip[0], *clip[1:][-(CLIP_MAX - 1):]], key=lambda t: t.frame)
    body = VerifyTrackRequest(query=run.state.request.query, parsed=parsed_query(run),
                              reference_clip=[clip_image(t) for t in shown],
                              candidate=run.state.frame_image(candidate.frame))
    out = await run.meter.call("vlm", VLM_VERIFY_TRACK, body, VerifyTrackResponse)
    return out.status == "ok" and bool(out.answer)


class SecondaryOut(StrictModel):
    frames: str
    count: int
    seed_frame: int | None = None


async def expand_from_secondary_view(run: Run, _: NoArgs) -> SecondaryOut:
    """The reference code's extra expansion from a distant high-scoring view; skipped (recorded) when it fails."""
    state = run.state
    if state.reference is None:
        raise ToolUsageError("missing_prerequisite", "call vlm_frame_expansion first")
    have = {t.frame for t in state.collected}
    best = max(state.scores.values(), default=0.0)
    pool = [f for f in state.frame_sets.get("ranked", []) if f not in have
            and state.scores.get(f, 0.0) > 0 and (state.scores[f] >= 4 or state.scores[f] == best)]
    if not pool:
        run.fallback("secondary_view_skipped:no_candidate")
        return SecondaryOut(frames="ste", count=0)
    pick = max(pool, key=lambda f: (min(abs(f - c) for c in have), -f))
    found = (await segments(run, [pick], state.threshold))[pick]
    mark_id = (await mark_target(run, pick, found))[1] if found.instances else None
    if mark_id is None:
        run.fallback(f"secondary_view_skipped:no_id:{pick}")
        return SecondaryOut(frames="ste", count=0, seed_frame=pick)
    seed = await render_target(run, track_of(pick, next(i for i in found.instances if i.id == mark_id)))
    fwd, bwd = await _expand_from(run, seed, state.options.ste_max_frames // 2, frozenset(have | {pick}))
    state.secondary = sorted([seed, *fwd.accepted, *bwd.accepted], key=lambda t: t.frame)
    state.frame_sets["ste"] = [t.frame for t in state.collected]
    return SecondaryOut(frames="ste", count=len(state.secondary), seed_frame=pick)


__all__ = [
    "CLEAR_ASSOCIATION_IOU",
    "CLIP_MAX",
    "MIN_ASSOCIATION_IOU",
    "START_WINDOW",
    "DirectionResult",
    "ExpansionArgs",
    "ExpansionOut",
    "Prepare",
    "SecondaryOut",
    "StopReason",
    "Verify",
    "associate",
    "clip_image",
    "expand_direction",
    "expand_from_secondary_view",
    "is_clear_association",
    "vlm_frame_expansion",
]
