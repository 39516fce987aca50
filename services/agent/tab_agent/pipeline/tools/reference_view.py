"""The Reference View (the skill's steps 6-7): the best ranked view and the target's mark id in it, then that view
with only the target boxed, which seeds the temporal expansion.

Mark selection (`mark_target`: numbered marks drawn, the VLM picks one) and target rendering (`render_target`: the
'target'-style image of the VLM's reference clip) are also how temporal expansion and re-identification name the
target in other frames.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Sequence
from dataclasses import dataclass

from pydantic import Field

from tab_agent.pipeline.context import PipelineFailure
from tab_agent.pipeline.endpoints import VISION_MARKS, VLM_SELECT_MARK
from tab_agent.pipeline.registry import NoArgs, ToolUsageError
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.state import Track
from tab_agent.pipeline.tools.filter import frame_set, segments
from tab_agent.pipeline.tools.parse import parsed_query
from tab_schemas.common import StrictModel
from tab_schemas.geometry import MaskedFrame
from tab_schemas.vision import FrameInstances, Instance, Mark, MarksRequest, MarksResponse
from tab_schemas.vlm import FrameImage, MarkBox, SelectMarkRequest, SelectMarkResponse

#: A frame whose only candidate scores below this is tried after the other ranked views: SAM3's default detection
#: threshold, so the candidate is one only a lowered threshold admitted (often a false positive of a similar class).
LONE_CANDIDATE_MIN_SCORE = 0.5
#: Distance (m) within which two views' single-view centroids are one object (`GroundOptions.cross_view_check`):
#: one view's masked depth covers one side of an object, so one object's centroids from two views lie a fraction of
#: its size apart, while same-class neighbours (chairs round a table, nightstands either side of a bed) stand half a
#: metre or more apart. Chosen from that geometry, not searched; measured on the tuning seeds (docs/evaluation.md).
CROSS_VIEW_RADIUS_M = 0.25


@dataclass(frozen=True)
class Named:
    """A target the VLM named in one view: the frame, the instance, the marks view it chose on, the candidates."""

    frame: int
    instance: Instance
    view: str
    candidates: int


class ArgmaxArgs(StrictModel):
    frames: str = Field(default="ranked", description="Ranked frame-set handle (vlm_score's output).")


class ArgmaxOut(StrictModel):
    reference_frame: int
    mark_id: int
    candidates: int
    marks_view: str
    tried: list[int]


async def argmax_image_and_seg_id(run: Run, args: ArgmaxArgs) -> ArgmaxOut:
    """The first ranked view where the VLM names the target among the marks.

    The prompt's single-candidate override takes a lone mark without a choice, so a lone candidate the segmenter
    itself doubts (`LONE_CANDIDATE_MIN_SCORE`) would be taken however wrong: the VLM ranked the frame for the
    object it saw, not for the mark (the real scan's shelf, docs/evaluation.md). Such a view is deferred behind the
    other ranked views and used only when none of them yields the target.
    """
    state = run.state
    ranked = frame_set(run, args.frames)
    tried: list[int] = []
    deferred: list[tuple[int, FrameInstances]] = []
    for frame in ranked[: state.schedule.view_tries]:
        tried.append(frame)
        found = (await segments(run, [frame], state.threshold))[frame]
        if not found.instances:
            run.fallback(f"no_instance_in_view:{frame}")
            continue
        if _doubtful_lone_candidate(run, found):
            deferred.append((frame, found))
            continue
        out = await _name_target(run, frame, found, tried)
        if out is not None:
            return await _cross_view_check(run, ranked, out) if state.options.cross_view_check else out
    for frame, found in deferred:
        run.fallback(f"lone_doubtful_candidate_used:{frame}")
        out = await _name_target(run, frame, found, tried)
        if out is not None:
            return out
    raise PipelineFailure("no_reference_view", "no ranked view holds an instance the VLM accepts", {"tried": tried})


async def _cross_view_check(run: Run, ranked: list[int], out: ArgmaxOut) -> ArgmaxOut:
    """`GroundOptions.cross_view_check`: the target named in the next two ranked views as well. Where those two
    name one object (single-view centroids within CROSS_VIEW_RADIUS_M) and the reference view's choice lies apart
    from both, the first of them becomes the reference view.

    A VLM's mark choice errs per view: a near tie in distance, a view-dependent relation seen from the other side,
    a target cut by the image border. Two views that agree outvote one; any other outcome keeps the reference view.
    The two extra views are named concurrently, and their masks are lifted to 3D by the geometry service.
    """
    # build imports this module (mark_target, track_of), so its reconstruct is imported where it is used
    from tab_agent.pipeline.tools.build import reconstruct

    state = run.state
    others = [f for f in ranked if f not in out.tried][:2]
    named = [n for n in await asyncio.gather(*(_named_in(run, f) for f in others)) if n is not None]
    if len(named) < 2 or state.reference is None:
        return out
    tracks = [state.reference, *(track_of(n.frame, n.instance) for n in named)]
    masks = [MaskedFrame(frame=t.frame, mask=t.mask) for t in tracks if t.mask]
    if len(masks) < len(tracks):
        return out
    clouds = await asyncio.gather(*(reconstruct(run, [m], f"{run.job_dir_ref}/views/check_{m.frame:05d}.ply")
                                    for m in masks))
    ref, first, second = (c.stats.centroid for c in clouds)
    if ref is None or first is None or second is None:
        return out
    if math.dist(first, second) > CROSS_VIEW_RADIUS_M or min(math.dist(ref, first), math.dist(ref, second)) \
            <= CROSS_VIEW_RADIUS_M:
        return out
    run.fallback(f"cross_view_check:{out.reference_frame}->{named[0].frame}")
    return _adopt(run, named[0], [*out.tried, *others])


async def _named_in(run: Run, frame: int) -> Named | None:
    """The target the VLM names in one more ranked view (segmented first, from the job's cache)."""
    found = (await segments(run, [frame], run.state.threshold))[frame]
    return await _named(run, frame, found) if found.instances else None


def _doubtful_lone_candidate(run: Run, found: FrameInstances) -> bool:
    return (run.state.schedule.defer_doubtful_lone_candidate and len(found.instances) == 1
            and found.instances[0].score < LONE_CANDIDATE_MIN_SCORE)


async def _name_target(run: Run, frame: int, found: FrameInstances, tried: list[int]) -> ArgmaxOut | None:
    """The reference view at `frame` if the VLM names a mark there (None, recorded, when it does not)."""
    named = await _named(run, frame, found)
    if named is None:
        run.fallback(f"no_id_in_view:{frame}")
        return None
    return _adopt(run, named, tried)


async def _named(run: Run, frame: int, found: FrameInstances) -> Named | None:
    """The instance the VLM names among `found`'s marks at `frame`, with its marks view; None where it names none."""
    view, mark_id = await mark_target(run, frame, found)
    inst = next((i for i in found.instances if i.id == mark_id), None)
    return None if inst is None else Named(frame, inst, view, len(found.instances))


def _adopt(run: Run, named: Named, tried: list[int]) -> ArgmaxOut:
    """Make `named` the job's reference view and target."""
    state = run.state
    state.reference = track_of(named.frame, named.instance)
    state.reference_score = state.scores.get(named.frame)
    state.marks_view = named.view
    return ArgmaxOut(reference_frame=named.frame, mark_id=named.instance.id, candidates=named.candidates,
                     marks_view=named.view, tried=list(tried))


async def mark_target(run: Run, frame: int, found: FrameInstances) -> tuple[str, int | None]:
    """Draw numbered marks on the frame's instances and ask the VLM which is the target: (marks view, id)."""
    marks = [Mark(id=i.id, box_xyxy=i.box_xyxy, mask=i.mask) for i in found.instances]
    view = await run.meter.call("vision", VISION_MARKS, MarksRequest(
        scene_id=run.state.scene.scene_id, frame=frame, marks=marks, style="marks",
        out=f"{run.job_dir_ref}/views/marks_{frame:05d}.png"), MarksResponse)
    return view.image, await select_mark(run, frame, view.image, found)


async def select_mark(run: Run, frame: int, image: str, found: FrameInstances) -> int | None:
    """The VLM's mark id; a single candidate is its id without a call (the prompt's single-candidate override)
    where the schedule allows it (`Schedule.single_candidate_shortcut`)."""
    ids = {i.id for i in found.instances}
    if len(found.instances) == 1 and run.state.schedule.single_candidate_shortcut:
        return found.instances[0].id
    body = SelectMarkRequest(query=run.state.request.query, parsed=parsed_query(run),
                             image=FrameImage(frame=frame, image=image),
                             marks=[MarkBox(id=i.id, box_xyxy=i.box_xyxy) for i in found.instances])
    out = await run.meter.call("vlm", VLM_SELECT_MARK, body, SelectMarkResponse)
    if out.status != "ok" or out.mark_id is None or out.mark_id not in ids:
        return None
    return out.mark_id


class TargetOut(StrictModel):
    reference_view: str
    frame: int
    box_xyxy: list[float]


async def segment_target_in_reference(run: Run, _: NoArgs) -> TargetOut:
    state = run.state
    if state.reference is None:
        raise ToolUsageError("missing_prerequisite", "call argmax_image_and_seg_id first")
    state.reference = await render_target(run, state.reference, out=f"{run.job_dir_ref}/reference_view.png")
    state.reference_view = state.reference.image
    return TargetOut(reference_view=state.reference.image or "", frame=state.reference.frame,
                     box_xyxy=state.reference.box_xyxy)


def track_of(frame: int, inst: Instance) -> Track:
    return Track(frame=frame, box_xyxy=list(inst.box_xyxy), mask=inst.mask, instance_id=inst.id)


async def render_target(run: Run, track: Track, out: str | None = None) -> Track:
    """The frame with only the target's box drawn (vision marks style 'target'), as the VLM's reference clip uses."""
    body = MarksRequest(scene_id=run.state.scene.scene_id, frame=track.frame, style="target",
                        marks=[Mark(id=0, box_xyxy=track.box_xyxy, mask=track.mask)],
                        out=out or f"{run.job_dir_ref}/clip/{track.frame:05d}.png")
    rendered = await run.meter.call("vision", VISION_MARKS, body, MarksResponse)
    return Track(frame=track.frame, box_xyxy=track.box_xyxy, mask=track.mask, instance_id=track.instance_id,
                 image=rendered.image)


async def render_targets(run: Run, tracks: Sequence[Track]) -> list[Track]:
    return list(await asyncio.gather(*(render_target(run, t) for t in tracks)))


__all__ = [
    "CROSS_VIEW_RADIUS_M",
    "LONE_CANDIDATE_MIN_SCORE",
    "ArgmaxArgs",
    "ArgmaxOut",
    "TargetOut",
    "argmax_image_and_seg_id",
    "mark_target",
    "render_target",
    "render_targets",
    "segment_target_in_reference",
    "select_mark",
    "track_of",
]
