"""The Think-Act-Build pipeline: typed tools over the vision, geometry and vlm services, and two planners."""

from tab_agent.pipeline.context import JobCancelled, JobContext, PipelineFailure, ToolCallError
from tab_agent.pipeline.grounding import run_grounding

__all__ = ["JobCancelled", "JobContext", "PipelineFailure", "ToolCallError", "run_grounding"]
