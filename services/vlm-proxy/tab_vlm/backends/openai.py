"""OpenAI-compatible chat completions over pooled async HTTP (vLLM, SGLang, Ollama, OpenAI, the simulated VLM)."""

from __future__ import annotations

import asyncio
import base64
import logging
import re
import time
from typing import Any

import httpx

from tab_vlm.backends.base import (
    BackendRejected,
    BackendUnavailable,
    ChatCall,
    Constraint,
    ImagePart,
    Message,
    Reply,
    VideoPart,
)
from tab_vlm.config import Settings

log = logging.getLogger(__name__)


def message_payload(message: Message) -> dict[str, Any]:
    """One message in OpenAI form: plain text stays a string; images become base64 `image_url` parts in order."""
    if all(isinstance(p, str) for p in message.parts):
        return {"role": message.role, "content": message.text}
    content: list[dict[str, Any]] = []
    for part in message.parts:
        if isinstance(part, ImagePart):
            url = "data:image/jpeg;base64," + base64.b64encode(part.jpeg).decode("ascii")
            content.append({"type": "image_url", "image_url": {"url": url}})
        elif isinstance(part, VideoPart):
            # vLLM reads `video/jpeg` data as the comma-separated base64 JPEG frames of one video
            frames = ",".join(base64.b64encode(f.jpeg).decode("ascii") for f in part.frames)
            content.append({"type": "video_url", "video_url": {"url": "data:video/jpeg;base64," + frames}})
        elif part:
            content.append({"type": "text", "text": part})
    return {"role": message.role, "content": content}


def constraint_payload(constraint: Constraint | None, mode: str) -> dict[str, Any]:
    """Request fields that constrain decoding: OpenAI `response_format` (vLLM, SGLang, OpenAI), vLLM's current
    `structured_outputs` extra body (`choice` / `json`, since v0.11), or its `guided_choice` / `guided_json` fields
    (removed in vLLM v0.12.0)."""
    if constraint is None or mode == "none":
        return {}
    if mode == "json_schema":
        schema = constraint.json_schema or {"type": "string", "enum": list(constraint.choices or ())}
        return {"response_format": {"type": "json_schema", "json_schema": {"name": constraint.name, "schema": schema}}}
    if mode == "guided_choice":
        if constraint.choices is not None:
            return {"guided_choice": list(constraint.choices)}
        return {"guided_json": constraint.json_schema}
    if constraint.choices is not None:
        return {"structured_outputs": {"choice": list(constraint.choices)}}
    return {"structured_outputs": {"json": constraint.json_schema}}


_STRUCTURED_WORDS = ("response_format", "json_schema", "guided_", "structured_output", "structured output",
                     "extra inputs are not permitted", "extra_forbidden")
_CONTEXT_WORDS = ("maximum context length", "maximum model length", "max_model_len", "context length",
                  "too many tokens", "prompt is too long")
_NO_IMAGE_WORDS = ("not a multimodal model", "does not support image", "image input is not supported",
                   "images are not supported", "unknown part type", "image_url", "multimodal", "vision")


def _error_text(response: httpx.Response) -> str:
    """The server's error message (OpenAI `{"error": {"message"}}`, vLLM's `{"message"}` or plain text), one line."""
    try:
        data = response.json()
    except ValueError:
        data = None
    if isinstance(data, dict):
        err = data.get("error", data)
        message = err.get("message", err) if isinstance(err, dict) else err
        text = str(message)
    else:
        text = response.text
    return " ".join(text.split())[:300]


def refused_structured_output(text: str) -> bool:
    """Whether a 400/422 refusal is about the structured-output fields (then the call is retried without them)."""
    low = text.lower()
    return any(w in low for w in _STRUCTURED_WORDS) and not any(w in low for w in _CONTEXT_WORDS)


def explain_refusal(status: int, text: str, *, images: int) -> str:
    """One line saying why the server refused a call and what to change, from vLLM's / OpenAI's error texts."""
    low = text.lower()
    videos = re.search(r"at most (\d+) video", low)
    if videos:
        return (f"the server takes at most {videos.group(1)} video(s) per prompt and the reference clip is sent as "
                f"one: start vLLM with --limit-mm-per-prompt '{{\"image\": {images}, \"video\": 1}}' or set "
                f"TAB_VLM_CLIP_AS_VIDEO=false (server: {text})")
    limit = re.search(r"at most (\d+) image", low)
    if limit:
        return (f"the server takes at most {limit.group(1)} image(s) per prompt and this call has {images}: start "
                f"vLLM with --limit-mm-per-prompt '{{\"image\": {images}}}' or lower TAB_VLM_MAX_IMAGES "
                f"(server: {text})")
    if any(w in low for w in _CONTEXT_WORDS):
        return (f"context too small for {images} image(s): raise the server's --max-model-len, or lower "
                f"TAB_VLM_MAX_PIXELS or TAB_VLM_MAX_IMAGES (server: {text})")
    if images and any(w in low for w in _NO_IMAGE_WORDS):
        return f"the served model does not accept images: serve a vision-language model (server: {text})"
    if refused_structured_output(text):
        return f"the server refused the structured-output fields: set TAB_VLM_STRUCTURED_OUTPUT (server: {text})"
    return f"VLM server refused the request ({status}): {text}"


class OpenAIBackend:
    """Chat completions with temperature 0 and per-kind token caps; transport errors become `BackendUnavailable`.

    A server that refuses the structured-output fields (400/422 naming them, e.g. an older Ollama) is retried once
    without them and remembered, so a deployment works with any OpenAI-compatible server. Any other refusal (too
    many images, context too small, a model without image input) raises `BackendRejected` saying what to change.
    """

    name = "openai"

    def __init__(self, settings: Settings, *, transport: httpx.AsyncBaseTransport | None = None) -> None:
        self._settings = settings
        self._structured = settings.structured_output
        headers = {"Authorization": f"Bearer {settings.api_key.get_secret_value()}"} if settings.api_key else {}
        self._client = httpx.AsyncClient(
            base_url=settings.base_url.rstrip("/") + "/",
            headers=headers,
            transport=transport,
            timeout=httpx.Timeout(settings.timeout_s, connect=settings.connect_timeout_s),
            limits=httpx.Limits(max_connections=settings.max_connections,
                                max_keepalive_connections=settings.max_connections),
        )

    def request_body(self, call: ChatCall, *, constrained: bool = True) -> dict[str, Any]:
        body: dict[str, Any] = {
            "model": self._settings.model,
            "messages": [message_payload(m) for m in call.messages],
            "max_tokens": call.max_tokens,
            "temperature": call.temperature,
        }
        if call.stop:
            body["stop"] = list(call.stop)
        if constrained:
            body.update(constraint_payload(call.constraint, self._structured))
        return body

    async def complete(self, call: ChatCall) -> Reply:
        constrained = call.constraint is not None and self._structured != "none"
        body = self.request_body(call, constrained=constrained)
        start = time.perf_counter()
        response = await self._post(body)
        if constrained and response.status_code in (400, 422) and refused_structured_output(_error_text(response)):
            log.warning("server refused structured output (%s: %s); sending prompts unconstrained from now on",
                        response.status_code, _error_text(response))
            self._structured = "none"
            response = await self._post(self.request_body(call, constrained=False))
        return self._reply(response, start, call.images)

    async def _post(self, body: dict[str, Any]) -> httpx.Response:
        try:
            async with asyncio.timeout(self._settings.timeout_s):
                return await self._client.post("chat/completions", json=body)
        except (TimeoutError, httpx.TimeoutException) as exc:
            raise BackendUnavailable(f"VLM server timed out after {self._settings.timeout_s:g} s") from exc
        except httpx.TransportError as exc:
            raise BackendUnavailable(f"VLM server unreachable: {type(exc).__name__}") from exc

    def _reply(self, response: httpx.Response, start: float, images: int) -> Reply:
        if response.status_code == 429 or (response.status_code >= 500 and response.status_code != 501):
            retry_after = response.headers.get("Retry-After")
            raise BackendUnavailable(
                f"VLM server answered {response.status_code}",
                retry_after_s=float(retry_after) if retry_after and retry_after.isdigit() else None,
            )
        if response.status_code >= 400:
            raise BackendRejected(explain_refusal(response.status_code, _error_text(response), images=images),
                                  status=response.status_code)
        try:
            data = response.json()
            text = data["choices"][0]["message"].get("content") or ""
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise BackendUnavailable("VLM server sent a malformed chat completion") from exc
        usage = data.get("usage") or {}
        details = usage.get("prompt_tokens_details") or {}
        return Reply(
            text=text,
            prompt_tokens=int(usage.get("prompt_tokens") or 0),
            completion_tokens=int(usage.get("completion_tokens") or 0),
            latency_ms=(time.perf_counter() - start) * 1000.0,
            cached_tokens=int(details.get("cached_tokens") or 0) if isinstance(details, dict) else 0,
        )

    async def ready(self) -> tuple[bool, str]:
        try:
            response = await self._client.get("models", timeout=self._settings.connect_timeout_s)
        except httpx.HTTPError as exc:
            return False, f"{self._settings.base_url} unreachable: {type(exc).__name__}"
        if response.status_code >= 400:
            return False, f"{self._settings.base_url}/models answered {response.status_code}"
        return True, f"{self._settings.base_url} ({self._settings.model})"

    async def aclose(self) -> None:
        await self._client.aclose()


__all__ = ["OpenAIBackend", "constraint_payload", "explain_refusal", "message_payload", "refused_structured_output"]
