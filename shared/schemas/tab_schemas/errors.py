"""Error codes that several processes write or read, declared once: the codes of the error envelope that more
than one service answers, and the reasons a grounding job fails with (`JobPublic.error.code`).

They are `StrEnum`s, so a member is its code string wherever a code is written (`ErrorBody.code`, a
`PipelineFailure`) or compared.
"""

from __future__ import annotations

from enum import StrEnum


class ErrorCode(StrEnum):
    """Codes of the error envelope answered by more than one service."""

    #: No registered scene with this id (or another tenant's): a 404 from the agent, vision and geometry alike.
    SCENE_NOT_FOUND = "scene_not_found"


def scene_not_found_message(scene_id: str) -> str:
    """The one wording of a missing scene, whoever says it."""
    return f"scene not found: {scene_id}"


class FailureCode(StrEnum):
    """Why a job failed: the pipeline's reasons, the planners' and the worker's."""

    SCENE_NOT_FOUND = ErrorCode.SCENE_NOT_FOUND.value
    NO_VALID_FRAMES = "no_valid_frames"
    QUERY_UNPARSEABLE = "query_unparseable"
    NO_TARGET_FRAMES = "no_target_frames"
    NO_REFERENCE_VIEW = "no_reference_view"
    NO_TARGET_MASKS = "no_target_masks"
    EMPTY_RECONSTRUCTION = "empty_reconstruction"
    #: The skill planner's step was refused by the tool registry.
    PLANNER_ERROR = "planner_error"
    #: The ReAct planner ran out of steps without a box.
    MAX_STEPS_REACHED = "max_steps_reached"
    #: The ReAct planner aborted naming no code of `ABORT_CODES`.
    ABORTED = "aborted"
    #: A tool service stayed unreachable or overloaded (retryable status) through the job's attempts.
    TOOL_UNAVAILABLE = "tool_unavailable"
    #: A tool service refused a call (a 4xx, or an answer that breaks its contract).
    TOOL_ERROR = "tool_error"
    TIMEOUT = "timeout"
    INTERNAL_ERROR = "internal_error"


#: The failures a planner may name in `Abort[...]` (the skill's exits); any other is reported as `ABORTED`.
ABORT_CODES = frozenset({
    FailureCode.NO_TARGET_FRAMES, FailureCode.NO_REFERENCE_VIEW, FailureCode.EMPTY_RECONSTRUCTION,
    FailureCode.NO_TARGET_MASKS, FailureCode.QUERY_UNPARSEABLE, FailureCode.NO_VALID_FRAMES,
})

__all__ = ["ABORT_CODES", "ErrorCode", "FailureCode", "scene_not_found_message"]
