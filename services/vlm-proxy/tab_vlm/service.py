"""The judgments the method asks of a VLM, independent of HTTP: render the prompt, call, parse, account.

Every per-frame judgment of a batch runs concurrently under one semaphore shared by all requests, so the VLM
server sees at most `TAB_VLM_CONCURRENCY` calls and can batch them; a reply never raises, a dead server does.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from pydantic import BaseModel, Field

from tab_common.errors import ServiceError, Unavailable
from tab_schemas.common import ModelAccounting
from tab_schemas.vlm import (
    ChatRequest,
    ChatResponse,
    FrameImage,
    ParsedQuery,
    ParseQueryRequest,
    ParseQueryResponse,
    PromptLayout,
    SceneFilterRequest,
    SceneFilterResponse,
    ScoreRequest,
    ScoreResponse,
    ScoreResult,
    SelectMarkRequest,
    SelectMarkResponse,
    VerifyTrackRequest,
    VerifyTrackResponse,
    YesNoResult,
)
from tab_vlm import metrics
from tab_vlm.backends.base import (
    BackendRejected,
    BackendUnavailable,
    ChatCall,
    Constraint,
    ImagePart,
    Message,
    Reply,
    VideoPart,
    VLMBackend,
)
from tab_vlm.config import Settings
from tab_vlm.images import ImageLoader
from tab_vlm.parsing import AnswerKind, MarkAnswer, Parsed, ScoreAnswer, parse_answer
from tab_vlm.prompts import PromptKind, build_messages, render_text

T = TypeVar("T")


class ScoreReply(BaseModel):
    """JSON schema the server is asked to follow for a score (the paper's output format)."""

    is_present: bool
    score: float = Field(ge=0, le=5)


@dataclass
class Judgment:
    parsed: Parsed
    raw: str | None
    accounting: ModelAccounting


_EXPECTED: dict[AnswerKind, str] = {
    "parse_query": 'a JSON object {"target_class": ..., "attributes": [...], "conditions": [...], '
                   '"scene_feature": ...}',
    "yes_no": 'one word, "yes" or "no"',
    "score": 'a JSON object {"is_present": true|false, "score": 0.0-5.0}',
    "mark": '"ID: <number>" with one of the IDs shown, or "ID: -1"',
}


def _scaled_box(box: Sequence[float] | None, scale: float) -> list[float] | None:
    return None if box is None else [round(v * scale, 1) for v in box]


class VLMService:
    def __init__(self, settings: Settings, backend: VLMBackend, images: ImageLoader) -> None:
        self.settings = settings
        self.backend = backend
        self.images = images
        self._slots = asyncio.Semaphore(settings.concurrency)

    async def parse_query(self, req: ParseQueryRequest) -> ParseQueryResponse:
        messages = self._messages("parse_query", [], query=req.query)
        constraint = Constraint(json_schema=ParsedQuery.model_json_schema(), name="parsed_query")
        j = await self._judge("parse_query", "parse_query", messages, constraint,
                              self.settings.max_tokens_parse_query, {}, frames=0)
        parsed = j.parsed.value if j.parsed.status == "ok" else None
        return ParseQueryResponse(status=j.parsed.status, parsed=parsed, raw=j.raw, accounting=j.accounting)

    async def scene_filter(self, req: SceneFilterRequest) -> SceneFilterResponse:
        async def one(frame: FrameImage) -> tuple[YesNoResult, ModelAccounting]:
            image = await self._load(frame.image)
            messages = self._messages("scene_filter", [image], layout=req.layout, query=req.query,
                                      parsed=req.parsed.model_dump(),
                                      scene_feature=req.parsed.scene_feature or req.query)
            j = await self._judge("scene_filter", "yes_no", messages, Constraint(choices=("yes", "no")),
                                  self.settings.max_tokens_yes_no, {}, frames=1)
            value = j.parsed.value if j.parsed.status == "ok" else None
            return YesNoResult(frame=frame.frame, status=j.parsed.status, answer=value, raw=j.raw), j.accounting

        results, acc = await self._batch([one(f) for f in req.frames])
        return SceneFilterResponse(results=results, accounting=acc)

    async def score(self, req: ScoreRequest) -> ScoreResponse:
        async def one(frame: FrameImage) -> tuple[ScoreResult, ModelAccounting]:
            image = await self._load(frame.image)
            messages = self._messages("score", [image], layout=req.layout, query=req.query,
                                      parsed=req.parsed.model_dump())
            constraint = Constraint(json_schema=ScoreReply.model_json_schema(), name="score")
            j = await self._judge("score", "score", messages, constraint, self.settings.max_tokens_score, {}, frames=1)
            answer: ScoreAnswer | None = j.parsed.value if j.parsed.status == "ok" else None
            return ScoreResult(
                frame=frame.frame, status=j.parsed.status, raw=j.raw,
                is_present=answer.is_present if answer else None, score=answer.score if answer else None,
            ), j.accounting

        results, acc = await self._batch([one(f) for f in req.frames])
        return ScoreResponse(results=results, accounting=acc)

    async def verify_track(self, req: VerifyTrackRequest) -> VerifyTrackResponse:
        frames = [*req.reference_clip, req.candidate]
        clip_pixels = self.settings.video_max_pixels if self.settings.clip_as_video else None
        clip = await asyncio.gather(*(self._load(f.image, clip_pixels) for f in req.reference_clip))
        candidate = await self._load(req.candidate.image)
        reference = [
            {"box_xyxy": _scaled_box(f.box_xyxy, img.scale), "width": img.width, "height": img.height}
            for f, img in zip(req.reference_clip, clip, strict=True)
        ]
        video = VideoPart(tuple(clip)) if self.settings.clip_as_video else None
        shown = [candidate] if video is not None else [*clip, candidate]
        messages = self._messages("verify_track", shown, video=video, query=req.query,
                                  parsed=req.parsed.model_dump(), reference=reference)
        j = await self._judge("verify_track", "yes_no", messages, Constraint(choices=("YES", "NO")),
                              self.settings.max_tokens_yes_no, {}, frames=len({f.frame for f in frames}))
        value = j.parsed.value if j.parsed.status == "ok" else None
        return VerifyTrackResponse(status=j.parsed.status, answer=value, raw=j.raw, accounting=j.accounting)

    async def select_mark(self, req: SelectMarkRequest) -> SelectMarkResponse:
        ids = [m.id for m in req.marks]
        if len(set(ids)) != len(ids):
            raise ServiceError("mark ids must be unique", code="validation_error", status_code=422,
                               details={"param": "marks"})
        image = await self._load(req.image.image)
        marks = [{"id": m.id, "box_xyxy": _scaled_box(m.box_xyxy, image.scale)} for m in req.marks]
        messages = self._messages("select_mark", [image], query=req.query, parsed=req.parsed.model_dump(),
                                  marks=marks, width=image.width, height=image.height)
        choices = (*(f"ID: {i}" for i in ids), "ID: -1")
        j = await self._judge("select_mark", "mark", messages, Constraint(choices=choices),
                              self.settings.max_tokens_mark, {"allowed_ids": ids}, frames=1)
        answer: MarkAnswer | None = j.parsed.value if j.parsed.status == "ok" else None
        return SelectMarkResponse(status=j.parsed.status, mark_id=answer.mark_id if answer else None, raw=j.raw,
                                  accounting=j.accounting)

    async def chat(self, req: ChatRequest) -> ChatResponse:
        call = ChatCall(
            messages=tuple(Message(m.role, (m.content,)) for m in req.messages),
            max_tokens=req.max_tokens, temperature=self.settings.temperature,
            stop=tuple(req.stop) if req.stop else None,
        )
        reply = await self._call("chat", call)
        acc = ModelAccounting(model_calls=1, prompt_tokens=reply.prompt_tokens,
                              cached_prompt_tokens=reply.cached_tokens,
                              completion_tokens=reply.completion_tokens, latency_ms=reply.latency_ms)
        return ChatResponse(content=reply.text, accounting=acc)

    def _messages(self, kind: PromptKind, images: list[ImagePart], *, layout: PromptLayout = "per_tool",
                  video: VideoPart | None = None, **variables: Any) -> tuple[Message, ...]:
        return build_messages(kind, images, override_dir=self.settings.prompts_dir, layout=layout, video=video,
                              **variables)

    async def _load(self, ref: str, max_pixels: int | None = None) -> ImagePart:
        return await asyncio.to_thread(self.images.load, ref, max_pixels)

    async def _judge(self, kind: str, answer: AnswerKind, messages: tuple[Message, ...], constraint: Constraint,
                     max_tokens: int, context: dict[str, Any], *, frames: int) -> Judgment:
        """Call, parse, and on an unparseable reply ask again (bounded) quoting what was wrong."""
        acc = ModelAccounting(frames=frames)
        history = list(messages)
        for attempt in range(self.settings.parse_retries + 1):
            call = ChatCall(tuple(history), max_tokens, self.settings.temperature, constraint)
            reply = await self._call(kind, call)
            acc += ModelAccounting(model_calls=1, images=call.images, prompt_tokens=reply.prompt_tokens,
                                   cached_prompt_tokens=reply.cached_tokens,
                                   completion_tokens=reply.completion_tokens, latency_ms=reply.latency_ms,
                                   retries=1 if attempt else 0)
            parsed = parse_answer(answer, reply.text, context)
            if parsed.status != "unparseable" or attempt == self.settings.parse_retries:
                break
            metrics.RETRIES.labels(kind).inc()
            correction = render_text("retry.user.j2", self.settings.prompts_dir, reason=parsed.reason,
                                     expected=_EXPECTED[answer])
            history += [Message("assistant", (reply.text,)), Message("user", (correction,))]
        metrics.ANSWERS.labels(kind, parsed.status).inc()
        return Judgment(parsed=parsed, raw=reply.text, accounting=acc)

    async def _call(self, kind: str, call: ChatCall) -> Reply:
        if call.images > self.settings.max_images:
            raise ServiceError(
                f"this call carries {call.images} images; the VLM server takes at most {self.settings.max_images} "
                f"per prompt (TAB_VLM_MAX_IMAGES, vLLM --limit-mm-per-prompt)", code="too_many_images",
                status_code=422, details={"images": call.images, "max_images": self.settings.max_images},
            )
        async with self._slots:
            metrics.IN_FLIGHT.inc()
            start = time.perf_counter()
            try:
                reply = await self.backend.complete(call)
            except BackendUnavailable as exc:
                metrics.FAILURES.labels(kind).inc()
                raise Unavailable(str(exc), code="vlm_unavailable",
                                  retry_after_s=exc.retry_after_s or self.settings.retry_after_s) from exc
            except BackendRejected as exc:
                raise ServiceError(str(exc), code="vlm_rejected", status_code=502,
                                   details={"upstream_status": exc.status}) from exc
            finally:
                metrics.IN_FLIGHT.dec()
        metrics.CALL_SECONDS.labels(kind).observe(time.perf_counter() - start)
        metrics.MODEL_CALLS.labels(kind).inc()
        metrics.IMAGES.labels(kind).inc(call.images)
        metrics.TOKENS.labels(kind, "prompt").inc(reply.prompt_tokens)
        metrics.TOKENS.labels(kind, "completion").inc(reply.completion_tokens)
        return reply

    async def _batch(self, jobs: list[Awaitable[tuple[T, ModelAccounting]]]) -> tuple[list[T], ModelAccounting]:
        """Run per-frame judgments concurrently; the first failure cancels the rest and is raised as itself.

        The accounting sums calls, images and tokens; its latency is the batch's wall time (calls overlap).
        """
        start = time.perf_counter()
        try:
            async with asyncio.TaskGroup() as group:
                tasks = [group.create_task(job) for job in jobs]  # type: ignore[arg-type]
        except* Exception as eg:
            raise eg.exceptions[0] from None
        results = [t.result() for t in tasks]
        acc = sum((a for _, a in results), ModelAccounting())
        acc.latency_ms = (time.perf_counter() - start) * 1000.0
        return [r for r, _ in results], acc


__all__ = ["Judgment", "ScoreReply", "VLMService"]
