"""Contract of the vlm-proxy: one endpoint per kind of judgment the method makes.

Every answer is parsed into a typed value or an explicit `unparseable` result carrying the raw text;
a reply is never raised as an exception. Images are artifact references read from the data root.

Status: 'ok' (a typed answer), 'unparseable' (no answer found in the reply, after one corrective retry) or
'invalid' (well-formed but not allowed: a mark id that was not shown, a score outside 0..5). `raw` is the
model's last reply text. In `accounting`, `latency_ms` is the time spent waiting for the VLM: the sum of the
calls for a single judgment, the wall time of the whole batch for scene-filter and score (calls overlap).
A VLM backend that is down or too slow is a 503 `vlm_unavailable` with Retry-After (retryable); a server that
refuses the request itself is a 502 `vlm_rejected`; a missing image is a 404 `artifact_not_found`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field

from tab_schemas.common import ArtifactRef, BoxXYXY, ModelAccounting, StrictModel


def _check_query(value: str) -> str:
    """A query of only whitespace names nothing to ground; refuse it before any model call."""
    if not value.strip():
        raise ValueError("query must contain a non-space character")
    return value


Query = Annotated[str, Field(min_length=1, max_length=1000), AfterValidator(_check_query)]
AnswerStatus = Literal["ok", "unparseable", "invalid"]
PromptLayout = Literal["shared_prefix", "per_tool"]
"""Where a per-frame judgment's instructions go. `per_tool` (the reference code's): each tool's own system
prompt, then the image and the question. `shared_prefix`: one system prompt holding the instructions of every
image-first judgment (the fine filter's and the scoring's, the paper's text unchanged), then the image, then the
name of the task and the query's own text, so that every judgment of one frame (and of later queries on the same
scene) starts with the same tokens: a server with prefix caching computes the instructions once and each image
once, and prefills only the task's name and the query text per call."""
_LAYOUT_DESCRIPTION = "Prompt layout (tab_schemas.vlm.PromptLayout): the same judgment, a cacheable prefix or not."
_RAW_DESCRIPTION = "The model's last reply text (for traces and debugging)."


class ParsedQuery(StrictModel):
    """The paper's query parse: target phrase (noun + at most two inherent adjectives, no spatial words)."""

    target_class: str = Field(min_length=1, max_length=100)
    attributes: list[str] = Field(default_factory=list)
    conditions: list[str] = Field(default_factory=list)
    scene_feature: str = ""


class FrameImage(StrictModel):
    """An image shown to the VLM; `box_xyxy` names the target box drawn on it, if any (colour pixels)."""

    frame: int = Field(ge=0)
    image: ArtifactRef
    box_xyxy: BoxXYXY | None = None


class ParseQueryRequest(StrictModel):
    query: Query


class ParseQueryResponse(StrictModel):
    status: AnswerStatus
    parsed: ParsedQuery | None
    raw: str | None = Field(default=None, description=_RAW_DESCRIPTION)
    accounting: ModelAccounting


class SceneFilterRequest(StrictModel):
    query: Query
    parsed: ParsedQuery
    frames: list[FrameImage] = Field(min_length=1, max_length=500)
    layout: PromptLayout = Field(default="shared_prefix", description=_LAYOUT_DESCRIPTION)


class YesNoResult(StrictModel):
    frame: int
    status: AnswerStatus
    answer: bool | None
    raw: str | None = Field(default=None, description=_RAW_DESCRIPTION)


class SceneFilterResponse(StrictModel):
    results: list[YesNoResult]
    accounting: ModelAccounting


class ScoreRequest(StrictModel):
    query: Query
    parsed: ParsedQuery
    frames: list[FrameImage] = Field(min_length=1, max_length=500)
    layout: PromptLayout = Field(default="shared_prefix", description=_LAYOUT_DESCRIPTION)


class ScoreResult(StrictModel):
    frame: int
    status: AnswerStatus
    is_present: bool | None
    score: float | None = Field(default=None, ge=0, le=5)
    raw: str | None = Field(default=None, description=_RAW_DESCRIPTION)


class ScoreResponse(StrictModel):
    results: list[ScoreResult]
    accounting: ModelAccounting


class VerifyTrackRequest(StrictModel):
    """Semantic Temporal Expansion: is the boxed target of the reference clip the same instance in `candidate`?"""

    query: Query
    parsed: ParsedQuery
    reference_clip: list[FrameImage] = Field(min_length=1, max_length=64)
    candidate: FrameImage


class VerifyTrackResponse(StrictModel):
    status: AnswerStatus
    answer: bool | None
    raw: str | None = Field(default=None, description=_RAW_DESCRIPTION)
    accounting: ModelAccounting


class MarkBox(StrictModel):
    """One numbered mark of a Set-of-Marks image; the box is rendered as text in the prompt."""

    id: int = Field(ge=0)
    box_xyxy: BoxXYXY


class SelectMarkRequest(StrictModel):
    """Set-of-Marks: which numbered instance is the target? (the paper's single-candidate rule applies)."""

    query: Query
    parsed: ParsedQuery
    image: FrameImage = Field(description="The marked image (vision /v1/marks output).")
    marks: list[MarkBox] = Field(min_length=1, max_length=200)


class SelectMarkResponse(StrictModel):
    """`mark_id` None with status 'ok' means the VLM answered -1 (no candidate matches)."""

    status: AnswerStatus
    mark_id: int | None
    raw: str | None = Field(default=None, description=_RAW_DESCRIPTION)
    accounting: ModelAccounting


class ChatMessage(StrictModel):
    role: Literal["system", "user", "assistant"]
    content: str = Field(max_length=200_000)


class ChatRequest(StrictModel):
    """One planner step (ReAct) through the VLM; text only."""

    messages: list[ChatMessage] = Field(min_length=1, max_length=200)
    max_tokens: int = Field(default=1024, ge=1, le=8192)
    stop: list[str] | None = Field(default=None, max_length=8)


class ChatResponse(StrictModel):
    content: str
    accounting: ModelAccounting


__all__ = [
    "AnswerStatus",
    "ChatMessage",
    "ChatRequest",
    "ChatResponse",
    "FrameImage",
    "MarkBox",
    "ParseQueryRequest",
    "ParseQueryResponse",
    "ParsedQuery",
    "SceneFilterRequest",
    "SceneFilterResponse",
    "ScoreRequest",
    "ScoreResponse",
    "ScoreResult",
    "SelectMarkRequest",
    "SelectMarkResponse",
    "VerifyTrackRequest",
    "VerifyTrackResponse",
    "YesNoResult",
]
