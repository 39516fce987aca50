"""The skill: its steps written once (`SKILL`), and the `skill` planner, a deterministic executor of them.

`SKILL` is the one definition of the steps' order, switches and wording: the `skill` planner walks it, the ReAct
planner's system prompt renders it (prompts/skill.md.j2), and the tests read it. The executor makes the calls the
ReAct planner makes when its LLM follows the skill (the simulated VLM's policy reproduces this sequence), so the
two planners can be compared on identical tool work.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from tab_agent.pipeline.context import PipelineFailure
from tab_agent.pipeline.run import Run
from tab_schemas.agent import GroundOptions

#: The options that switch a conditional step on, as the ReAct planner's task message states them.
Switch = Literal["ste", "secondary_view", "mge"]


@dataclass(frozen=True)
class SkillStep:
    """One step of the skill: where it stands in the skill text, what it does, the tool call it makes."""

    number: str
    title: str
    tool: str
    does: str
    #: What the skill text says after `does`: checks, fallbacks, when to Abort.
    notes: str = ""
    #: How the skill text names the call (default: the tool's name).
    call: str = ""
    args: dict[str, Any] = field(default_factory=dict)
    #: The option that switches the step on; None: always taken.
    switch: Switch | None = None

    @property
    def thought(self) -> str:
        """What the `skill` planner records as the step's Thought."""
        return f"Step {self.number}, {self.title}: {self.does}"

    @property
    def call_text(self) -> str:
        return self.call or f"`{self.tool}`"


SKILL: tuple[SkillStep, ...] = (
    SkillStep("1", "Query Analysis", "query_parse",
              "Parse the user's natural language query to extract the target_class, visual attributes, spatial "
              "conditions, and global scene_feature."),
    SkillStep("2", "Initialize Image Registry", "read_image_files", "Index all frames of the scene video."),
    SkillStep("3", "Coarse Filtering (Object Masks)", "object_filter",
              "Retain only images containing the target_class.",
              notes="*Critical Check*: If 0 images remain, do not proceed. The threshold is too high: retry with the "
              "next lower value. If no lower value is left, Abort with `no_target_frames`."),
    SkillStep("4", "Fine Filtering (Scene Semantics)", "vlm_filter", "Verify if images match the scene_feature.",
              notes="*Fallback Strategy*: If this filter removes ALL images, revert to the result of Coarse Filtering "
              "(the tool does this).", args={"frames": "coarse"}),
    SkillStep("5", "Scoring & Ranking", "vlm_score",
              "Score the remaining images against the query's attributes and conditions.",
              notes="Sort in descending order.", args={"frames": "fine"}),
    SkillStep("6", "Optimal View & Target Selection", "argmax_image_and_seg_id",
              "Traverse the ranked images to find the Reference View and the Object ID in it that best matches the "
              "query.", notes="If no view works, Abort with `no_reference_view`.", args={"frames": "ranked"}),
    SkillStep("7", "Reference Target Isolation", "segment_target_in_reference",
              "Generate a visualization isolating the Object ID."),
    SkillStep("8", "Temporal Expansion (Video Tracking)", "vlm_frame_expansion",
              "Track the target frame-by-frame forward and backward from the Reference View, the VLM verifying "
              "identity.", call="`vlm_frame_expansion`, when temporal expansion is enabled", switch="ste"),
    SkillStep("8b", "Secondary View Expansion", "expand_from_secondary_view",
              "Expand from a distant, high-scoring secondary view as well.",
              call="`expand_from_secondary_view`, when the secondary view is enabled", switch="secondary_view"),
    SkillStep("9", "Candidate Segmentation", "segment_all_target_object",
              "Collect the target's mask in every verified frame."),
    SkillStep("10", "Initial 3D Reconstruction", "reconstruct_point_cloud", "Build the preliminary cloud.",
              call="`reconstruct_point_cloud` with masks `candidates`", args={"masks": "candidates"}),
    SkillStep("11", "Multi-View Geometric Expansion", "centroid_complete",
              "Project the target's 3D centroid across other frames with z-buffer checks and segment it there.",
              call="`centroid_complete`, when geometric expansion is enabled", args={"cloud": "prelim"},
              switch="mge"),
    SkillStep("12", "Final Dense 3D Reconstruction", "reconstruct_point_cloud",
              "Rebuild the cloud from the collected and the geometrically expanded masks.",
              call="`reconstruct_point_cloud` with masks `final`, when geometric expansion is enabled",
              args={"masks": "final"}, switch="mge"),
    SkillStep("13", "3D Bounding Box Calculation", "calculate_bbox",
              "Compute the box of the last reconstructed cloud, then `Finish`.",
              call="`calculate_bbox` on cloud `final`, or `prelim` without geometric expansion"),
)


def switches(options: GroundOptions) -> dict[str, bool]:
    """Which conditional steps this job takes."""
    return {"ste": options.ste, "mge": options.mge, "secondary_view": options.secondary_view}


async def run_skill(run: Run) -> None:
    """Take the skill's steps in order; fallbacks are taken inside the tools or here (threshold ladder), all
    recorded. The coarse filter walks the threshold ladder and the box is computed on the last cloud built."""
    on = switches(run.state.options)
    cloud = "prelim"
    for step in SKILL:
        if step.switch is not None and not on[step.switch]:
            continue
        if step.tool == "object_filter":
            await _coarse_filter(run, step)
            continue
        observation = await _take(run, step, {"cloud": cloud} if step.tool == "calculate_bbox" else step.args)
        if step.tool == "reconstruct_point_cloud":
            cloud = str(observation["cloud"])


async def _coarse_filter(run: Run, step: SkillStep) -> None:
    """The skill's critical check: no frame at a threshold means the next lower one, never proceeding empty."""
    for threshold in run.state.ladder():
        if (await _take(run, step, {"threshold": threshold}))["count"] > 0:
            return
    raise PipelineFailure("no_target_frames", "no frame holds the target class at any threshold of the ladder")


async def _take(run: Run, step: SkillStep, args: dict[str, Any]) -> dict[str, Any]:
    record = await run.invoke(step.tool, args, step.thought)
    if record.error is not None:
        raise PipelineFailure("planner_error", f"skill step {step.tool} was refused: {record.error['message']}")
    return record.observation or {}


__all__ = ["SKILL", "SkillStep", "Switch", "run_skill", "switches"]
