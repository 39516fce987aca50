"""The tools: the paper's tool table (plus the reference code's secondary view), one module per concept, and their
registry in the skill's order.

parse (query analysis), filter (frame index, coarse and fine filter, scoring), reference_view (best view, marks,
the boxed target), temporal_expansion (STE), geometric_expansion (MGE), build (masks, reconstruction, the box).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from tab_agent.pipeline.registry import NoArgs, Tool, ToolRegistry
from tab_agent.pipeline.tools import build, filter, geometric_expansion, parse, reference_view, temporal_expansion

_TOOLS: list[Tool[Any, Any]] = [
    Tool("query_parse",
         "Parses the job's natural-language query into target_class (noun plus up to two inherent adjectives), "
         "attributes, conditions and scene_feature. The parse is kept by the pipeline and used by every later "
         "tool; never pass it back.", NoArgs, parse.ParseOut, parse.query_parse, "parse", 0.05),
    Tool("read_image_files",
         "Indexes the scene's valid, posed frames (subsampled to max_frames when set) into the frame set 'all'.",
         NoArgs, filter.FramesOut, filter.read_image_files, "index", 0.08),
    Tool("object_filter",
         "Coarse filter: keeps the frames of 'all' where the segmenter (or detector) finds the target_class with a "
         "score above `threshold`, as the frame set 'coarse'. If 0 frames remain, call it again with the next "
         "lower threshold of lower_thresholds_left; the lowered threshold is kept for every later step.",
         filter.ObjectFilterArgs, filter.ObjectFilterOut, filter.object_filter, "coarse_filter", 0.2),
    Tool("vlm_filter",
         "Fine filter: the VLM checks whether frames of 'coarse' (at most vlm_filter_max_frames, spread over "
         "time) satisfy the scene_feature; yields the frame set 'fine'. If it removes every frame it reverts to "
         "the coarse frames by itself.", filter.VlmFilterArgs, filter.FramesOut, filter.vlm_filter, "fine_filter", 0.3),
    Tool("vlm_score",
         "Scores each frame of 'fine' from 0 to 5 for how well it shows the target with its attributes and "
         "conditions, and ranks them best first as the frame set 'ranked'.",
         filter.VlmScoreArgs, filter.ScoreOut, filter.vlm_score, "score", 0.4),
    Tool("argmax_image_and_seg_id",
         "Walks 'ranked' from the best frame: segments the target class, draws numbered marks and asks the VLM "
         "which mark is the target; a view without a usable id passes to the next ranked view. Sets the "
         "reference frame and the target's mark id.",
         reference_view.ArgmaxArgs, reference_view.ArgmaxOut, reference_view.argmax_image_and_seg_id,
         "reference_view", 0.5),
    Tool("segment_target_in_reference",
         "Draws only the chosen target's box on the reference frame: the 'Reference View' that seeds the "
         "temporal expansion.",
         NoArgs, reference_view.TargetOut, reference_view.segment_target_in_reference, "reference_target", 0.55),
    Tool("vlm_frame_expansion",
         "Semantic Temporal Expansion: from the reference frame, forward then backward, each adjacent frame is "
         "verified by the VLM against the growing clip of boxed target views; a direction stops at its first NO, "
         "at a frame without the target, or at its half of the budget. Yields the frame set 'ste'.",
         temporal_expansion.ExpansionArgs, temporal_expansion.ExpansionOut, temporal_expansion.vlm_frame_expansion,
         "ste", 0.65),
    Tool("expand_from_secondary_view",
         "Optional: picks a high-scoring ranked frame far from the collected ones, identifies the target there "
         "and runs the temporal expansion from it too, adding its frames to 'ste' (no frame twice).",
         NoArgs, temporal_expansion.SecondaryOut, temporal_expansion.expand_from_secondary_view, "secondary_view", 0.7),
    Tool("segment_all_target_object",
         "Collects the target's mask in every frame of 'ste' (the reference frame included) as the mask set "
         "'candidates' for reconstruction.",
         NoArgs, build.MaskSetOut, build.segment_all_target_object, "segment", 0.72),
    Tool("reconstruct_point_cloud",
         "Lifts a mask set into a cleaned 3D point cloud (depth back-projection, outlier removal, largest "
         "cluster): 'candidates' gives the preliminary cloud 'prelim', 'final' the final cloud 'final'.",
         build.ReconstructArgs, build.CloudOut, build.reconstruct_point_cloud, "reconstruct", 0.8),
    Tool("centroid_complete",
         "Multi-View Geometric Expansion: projects the preliminary cloud into the coarse-filter frames not yet "
         "collected, keeps the visible ones (depth z-buffer test) and segments the target there with point "
         "prompts; yields the mask set 'final' (collected plus new frames).",
         geometric_expansion.MgeArgs, geometric_expansion.MgeOut, geometric_expansion.centroid_complete, "mge", 0.9),
    Tool("calculate_bbox",
         "Computes the axis-aligned 3D bounding box [cx, cy, cz, dx, dy, dz] of a cloud ('final', or 'prelim' "
         "when the geometric expansion is not used). This is the task's answer.",
         build.BBoxArgs, build.BBoxOut, build.calculate_bbox, "bbox", 0.97),
]


@lru_cache(maxsize=1)
def default_registry() -> ToolRegistry:
    registry = ToolRegistry()
    for tool in _TOOLS:
        registry.register(tool)
    return registry


__all__ = ["default_registry"]
