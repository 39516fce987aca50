"""The `skill` planner: a deterministic executor of the skill's steps over the tool registry.

It makes the same calls the ReAct planner makes when its LLM follows the skill (the simulated VLM's policy
reproduces this sequence), so the two planners can be compared on identical tool work.
"""

from __future__ import annotations

from typing import Any

from tab_agent.pipeline.api import PipelineFailure
from tab_agent.pipeline.run import Run

_THOUGHTS = {
    "query_parse": "Step 1, Query Analysis: parse the query into target class, attributes, conditions, scene feature.",
    "read_image_files": "Step 2, Initialize Image Registry: index the scene's frames.",
    "object_filter": "Step 3, Coarse Filtering: keep frames containing the target class.",
    "vlm_filter": "Step 4, Fine Filtering: verify the scene feature with the VLM.",
    "vlm_score": "Step 5, Scoring & Ranking: score the remaining frames against the query.",
    "argmax_image_and_seg_id": "Step 6, Optimal View & Target Selection: best view and the target's mark id.",
    "segment_target_in_reference": "Step 7, Reference Target Isolation: draw only the target's box.",
    "vlm_frame_expansion": "Step 8, Temporal Expansion: track the target forward and backward.",
    "expand_from_secondary_view": "Step 8b, Secondary-view expansion from a distant high-scoring view.",
    "segment_all_target_object": "Step 9, Candidate Segmentation: collect the target masks.",
    "reconstruct_point_cloud": "Step 10/12, Reconstruction of the target cloud from the mask set.",
    "centroid_complete": "Step 11, Geometric Multi-View Expansion: project the centroid into other frames.",
    "calculate_bbox": "Step 13, 3D Bounding Box Calculation.",
}


def skill_thought(tool: str) -> str:
    return _THOUGHTS[tool]


async def run_skill(run: Run) -> None:
    """Run the skill's steps; fallbacks are taken inside the tools or here (threshold ladder), all recorded."""
    opts = run.state.options
    await _step(run, "query_parse", {})
    await _step(run, "read_image_files", {})
    for threshold in run.state.ladder():
        if (await _step(run, "object_filter", {"threshold": threshold}))["count"] > 0:
            break
    else:
        raise PipelineFailure("no_target_frames", "no frame holds the target class at any threshold of the ladder")
    await _step(run, "vlm_filter", {"frames": "coarse"})
    await _step(run, "vlm_score", {"frames": "fine"})
    await _step(run, "argmax_image_and_seg_id", {"frames": "ranked"})
    await _step(run, "segment_target_in_reference", {})
    if opts.ste:
        await _step(run, "vlm_frame_expansion", {})
    if opts.secondary_view:
        await _step(run, "expand_from_secondary_view", {})
    await _step(run, "segment_all_target_object", {})
    await _step(run, "reconstruct_point_cloud", {"masks": "candidates"})
    cloud = "prelim"
    if opts.mge:
        await _step(run, "centroid_complete", {"cloud": "prelim"})
        await _step(run, "reconstruct_point_cloud", {"masks": "final"})
        cloud = "final"
    await _step(run, "calculate_bbox", {"cloud": cloud})


async def _step(run: Run, tool: str, args: dict[str, Any]) -> dict[str, Any]:
    record = await run.invoke(tool, args, skill_thought(tool))
    if record.error is not None:
        raise PipelineFailure("planner_error", f"skill step {tool} was refused: {record.error['message']}")
    return record.observation or {}


__all__ = ["run_skill", "skill_thought"]
