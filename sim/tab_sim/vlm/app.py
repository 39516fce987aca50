"""The simulated VLM's HTTP surface: OpenAI `POST /v1/chat/completions` and `GET /v1/models`, plus `/sim/stats`.

Latency model (for benchmarks): each call costs `call_latency_ms + image_latency_ms * images + extra_latency_ms`
plus its tokens' time in `tab_sim.latency.VLMLatency` (the uncached part of the prompt prefilled at a rate shared
by the calls in flight, then decode), and at most `capacity` calls are served at once (a semaphore; excess calls
wait), like a batching server. The simulator works out its answer during the modeled prefill, not after it:
its CPU time stands for no cost of the model it imitates.
"""

from __future__ import annotations

import asyncio
import hashlib
import importlib
import math
import time
import uuid
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from tab_sim.latency import PromptPart, VLMLatency
from tab_sim.vlm.config import SimVLMSettings
from tab_sim.vlm.faults import apply_faults, request_rng
from tab_sim.vlm.judge import Judge
from tab_sim.vlm.knowledge import SimKnowledge
from tab_sim.vlm.reading import UnreadableRequest, read_request


class CallStats:
    """Calls served and the most that were ever in flight at once (tests check the proxy's bound with it)."""

    def __init__(self) -> None:
        self.calls = 0
        self.in_flight = 0
        self.peak_in_flight = 0

    def as_dict(self) -> dict[str, int]:
        return {"calls": self.calls, "in_flight": self.in_flight, "peak_in_flight": self.peak_in_flight}


def _error(status: int, message: str, kind: str) -> JSONResponse:
    """OpenAI's error shape, so clients handle it as they would a real server's."""
    return JSONResponse(status_code=status, content={"error": {"message": message, "type": kind, "code": status}})


def _planner_reply(messages: list[dict[str, str]], knowledge: SimKnowledge) -> str | None:
    """Delegate a ReAct step to `tab_sim.vlm.react_policy.next_reply`; None if that module is not installed."""
    try:
        policy = importlib.import_module("tab_sim.vlm.react_policy")
    except ModuleNotFoundError as exc:
        if exc.name != "tab_sim.vlm.react_policy":
            raise
        return None
    return str(policy.next_reply(messages, knowledge))


def _prompt_parts(body: dict[str, Any], per_image: int, per_video_frame: int) -> list[PromptPart]:
    """The prompt as the prefix cache sees it: each text part keyed by its text (its tokens: characters / 4),
    each image or video by its content hash; a message's first part carries its role. A video's frames are
    merged in pairs (its frame count padded to even)."""
    parts: list[PromptPart] = []
    for message in body.get("messages", []):
        content = message.get("content")
        items = [{"type": "text", "text": content}] if isinstance(content, str) else (content or [])
        role = f"<{message.get('role')}>"
        for item in items:
            if item.get("type") == "text":
                text = str(item.get("text", ""))
                parts.append((role + "t:" + text, math.ceil(len(text) / 4)))
            elif item.get("type") == "image_url":
                url = str((item.get("image_url") or {}).get("url", ""))
                parts.append((role + "i:" + hashlib.sha256(url.encode()).hexdigest(), per_image))
            elif item.get("type") == "video_url":
                url = str((item.get("video_url") or {}).get("url", ""))
                frames = url.count(",")
                parts.append((role + "v:" + hashlib.sha256(url.encode()).hexdigest(),
                              per_video_frame * (frames + frames % 2)))
            role = ""
    return parts


def _usage(parts: list[PromptPart], reply: str, cached: int) -> dict[str, Any]:
    """Token counts as vLLM reports them, with the cached prefix in `prompt_tokens_details`."""
    prompt = sum(tokens for _, tokens in parts)
    completion = max(1, math.ceil(len(reply) / 4))
    return {"prompt_tokens": prompt, "completion_tokens": completion, "total_tokens": prompt + completion,
            "prompt_tokens_details": {"cached_tokens": cached}}


def create_app(settings: SimVLMSettings | None = None, knowledge: SimKnowledge | None = None) -> FastAPI:
    settings = settings or SimVLMSettings()
    knowledge = knowledge or SimKnowledge(settings.data_dir, thumb_size=settings.thumb_size)
    judge = Judge(knowledge, settings)
    capacity = asyncio.Semaphore(settings.capacity)
    tokens = VLMLatency(settings.prefill_tokens_per_s, settings.decode_ms_per_token / 1000.0,
                        settings.prefix_cache_tokens)
    stats = CallStats()
    app = FastAPI(title="simulated VLM (test double, not a model)")
    app.state.stats = stats
    app.state.knowledge = knowledge

    @app.get("/v1/models")
    async def models() -> dict[str, Any]:
        """The one model name this simulator answers to."""
        return {"object": "list", "data": [{"id": settings.model_name, "object": "model", "owned_by": "tab-sim"}]}

    @app.get("/sim/stats")
    async def sim_stats() -> dict[str, int]:
        """Calls served and the peak number in flight."""
        return stats.as_dict()

    @app.post("/reset_prefix_cache")
    async def reset_prefix_cache() -> dict[str, int]:
        """Empty the latency model's prefix cache (vLLM's endpoint of that name): a benchmark's cold query."""
        return {"dropped_tokens": tokens.reset_cache()}

    @app.post("/v1/chat/completions")
    async def chat_completions(request: Request) -> JSONResponse:
        """Answer one chat completion from what its images show (or delegate a planner step)."""
        try:
            body = await request.json()
            read = read_request(body["messages"])
        except (ValueError, KeyError, TypeError, UnreadableRequest) as exc:
            return _error(400, f"unreadable request: {exc}", "invalid_request_error")
        async with capacity:
            stats.calls += 1
            stats.in_flight += 1
            stats.peak_in_flight = max(stats.peak_in_flight, stats.in_flight)
            try:
                if read.kind == "planner" and read.images:
                    return _error(400, "unrecognised prompt with images", "invalid_request_error")
                delay = settings.call_latency_ms + settings.image_latency_ms * len(read.images)
                await asyncio.sleep((delay + settings.extra_latency_ms) / 1000.0)
                parts = _prompt_parts(body, settings.tokens_per_image, settings.tokens_per_video_frame)
                cached = tokens.cached_tokens(parts)
                prompt_tokens = sum(t for _, t in parts)
                if read.kind == "planner":
                    work = asyncio.to_thread(_planner_reply, read.plain_messages, knowledge)
                else:
                    work = asyncio.to_thread(judge.answer, read)
                answer, _ = await asyncio.gather(work, tokens.prefill(prompt_tokens, cached, parts))
                if answer is None:
                    return _error(501, "no planner policy: tab_sim.vlm.react_policy is not installed",
                                  "not_implemented")
                text = answer if read.kind == "planner" else apply_faults(answer, settings,
                                                                          request_rng(settings.seed, body))
                usage = _usage(parts, text, cached)
                await tokens.decode(usage["completion_tokens"])
            except UnreadableRequest as exc:
                return _error(400, str(exc), "invalid_request_error")
            finally:
                stats.in_flight -= 1
        return JSONResponse({
            "id": f"chatcmpl-sim-{uuid.uuid4().hex[:12]}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": settings.model_name,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
            "usage": usage,
        })

    return app


__all__ = ["CallStats", "create_app"]
