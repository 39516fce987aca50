"""The pipeline's entry, `run_grounding`: one job from request to `GroundResult`, with its trace, result and
picture under jobs/<id>/."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from tab_agent.pipeline.box_views import draw_box_views, pick_frames
from tab_agent.pipeline.context import JobContext, PipelineFailure, ToolCallError
from tab_agent.pipeline.meter import Meter
from tab_agent.pipeline.planners.react import run_react
from tab_agent.pipeline.planners.skill import run_skill
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.state import PipelineState
from tab_agent.pipeline.tools import default_registry
from tab_agent.pipeline.trace import Trace
from tab_common.artifacts import atomic_write_bytes
from tab_scenes.proposals import snapped_box
from tab_scenes.store import SceneNotFound, load_scene
from tab_schemas.agent import GroundRequest, GroundResult
from tab_schemas.scene import SceneModel

log = logging.getLogger(__name__)


def new_run(request: GroundRequest, scene: SceneModel, ctx: JobContext) -> Run:
    """A job's run: fresh state, the default tool registry, an empty trace and meter."""
    return Run(ctx=ctx, state=PipelineState(request=request, scene=scene, job_id=ctx.job_id),
               registry=default_registry(), trace=Trace(ctx.job_id, request.options.planner, request.query),
               meter=Meter(ctx))


async def run_grounding(request: GroundRequest, ctx: JobContext) -> GroundResult:
    """Ground `request.query` in its scene; raises `PipelineFailure` (with a reason code) instead of a bogus box."""
    start = time.perf_counter()
    try:
        scene = load_scene(Path(ctx.data_root), request.scene_id)
    except SceneNotFound as exc:
        raise PipelineFailure("scene_not_found", str(exc)) from exc
    opts = request.options
    run = new_run(request, scene, ctx)
    await ctx.emit("stage", stage="pipeline", message=f"planner={opts.planner} ste={opts.ste} mge={opts.mge}")
    outcome: dict[str, object] = {"status": "running"}
    try:
        await (run_skill(run) if opts.planner == "skill" else run_react(run))
        result = await _result(run, start)
        outcome = {"status": "succeeded", "box": result.aabb.as_list()}
        await run.meter.report()
        await ctx.set_stage("done", 1.0)
        return result
    except PipelineFailure as exc:
        outcome = {"status": "failed", "code": exc.code, "message": exc.message}
        await run.meter.report()
        raise
    except BaseException as exc:
        outcome = {"status": "aborted", "error": type(exc).__name__}
        raise
    finally:
        if run.state.early_fine is not None:
            run.state.early_fine.cancel()
        if run.state.encoding is not None:
            run.state.encoding.cancel()
        _write(run, "trace.json", run.trace.to_json(
            outcome=outcome, fallbacks=run.state.fallbacks, accounting=run.meter.accounting.model_dump(),
            timings=run.meter.timings))


async def _result(run: Run, start: float) -> GroundResult:
    state = run.state
    bbox = state.bbox
    assert bbox is not None and bbox.aabb is not None  # the planners only return after calculate_bbox succeeded
    ste_frames = [t.frame for t in state.collected]
    mge_frames = [t.frame for t in state.mge]
    artifacts = {"trace": f"{run.job_dir_ref}/trace.json", "result": f"{run.job_dir_ref}/result.json",
                 "masks": f"{run.job_dir_ref}/masks.json"}
    cloud = state.clouds["boxed"].cloud
    if cloud:
        artifacts["target_ply"] = cloud
    if state.reference_view:
        artifacts["reference_view"] = state.reference_view
    if state.marks_view:
        artifacts["marks_view"] = state.marks_view
    try:
        with run.meter.stage("render"):
            picture = await draw_box_views(run, pick_frames(ste_frames + mge_frames, state.reference.frame
                                                            if state.reference else None))
        if picture:
            artifacts["box_views"] = picture
    except ToolCallError as exc:
        log.warning("box picture skipped: %s", exc)
    masks = {str(m.frame): m.mask for m in state.mask_sets.get("final", state.mask_sets.get("candidates", []))}
    _write(run, "masks.json", json.dumps(masks, indent=1))
    result = GroundResult(
        aabb=bbox.aabb, obb=bbox.obb, confidence=confidence(state.reference_score, len(ste_frames) + len(mge_frames),
                                                            len(state.fallbacks)),
        num_points=bbox.num_points, parsed_query=state.parsed,
        reference_frame=state.reference.frame if state.reference else None,
        mark_id=state.reference.instance_id if state.reference else None,
        ste_frames=ste_frames, mge_frames=mge_frames, threshold_used=state.threshold, fallbacks=list(state.fallbacks),
        artifacts=artifacts, planner=state.options.planner, stages_run=run.trace.tools_run,
        timings=dict(run.meter.timings), accounting=run.meter.accounting.model_copy(deep=True),
        wall_s=round(time.perf_counter() - start, 3),
        snapped_box=snapped_box(Path(run.ctx.data_root), run.state.scene, bbox.aabb.as_list()),
    )
    _write(run, "result.json", result.model_dump_json(indent=1))
    return result


def confidence(reference_score: float | None, frames: int, fallbacks: int) -> float:
    """A heuristic in [0.05, 1]: how sure the VLM was of the reference view, how many views built the box,
    less for each fallback taken."""
    semantic = (reference_score if reference_score is not None else 2.5) / 5.0
    coverage = min(1.0, frames / 16)
    return round(max(0.05, min(1.0, 0.6 * semantic + 0.4 * coverage - 0.1 * fallbacks)), 3)


def _write(run: Run, name: str, text: str) -> None:
    atomic_write_bytes(run.job_dir / name, text.encode())


__all__ = ["confidence", "run_grounding"]
