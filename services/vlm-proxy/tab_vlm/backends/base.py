"""What a backend is asked (one chat call, with images and an optional answer constraint) and what it returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol


@dataclass(frozen=True)
class ImagePart:
    """One encoded image of a message, in the order it is shown; `scale` = sent size / source size."""

    jpeg: bytes
    width: int
    height: int
    scale: float = 1.0


@dataclass(frozen=True)
class VideoPart:
    """Frames shown as one video input, in temporal order (the paper's reference clip: Qwen3-VL merges each
    pair of frames into one grid of visual tokens, so a clip costs about a third of the same frames as images)."""

    frames: tuple[ImagePart, ...]


@dataclass(frozen=True)
class Message:
    """A chat message whose content is text, images and videos interleaved, in order."""

    role: Literal["system", "user", "assistant"]
    parts: tuple[str | ImagePart | VideoPart, ...]

    @property
    def text(self) -> str:
        return "".join(p for p in self.parts if isinstance(p, str))

    @property
    def images(self) -> int:
        """Pictures shown: images plus the frames of videos."""
        return sum(1 if isinstance(p, ImagePart) else len(p.frames) if isinstance(p, VideoPart) else 0
                   for p in self.parts)


@dataclass(frozen=True)
class Constraint:
    """Structured-output hint: a JSON schema for JSON answers, or the allowed literal replies for choices."""

    json_schema: dict[str, Any] | None = None
    choices: tuple[str, ...] | None = None
    name: str = "answer"


@dataclass(frozen=True)
class ChatCall:
    messages: tuple[Message, ...]
    max_tokens: int
    temperature: float = 0.0
    constraint: Constraint | None = None
    stop: tuple[str, ...] | None = None

    @property
    def images(self) -> int:
        return sum(m.images for m in self.messages)


@dataclass
class Reply:
    text: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_ms: float = 0.0
    cached_tokens: int = 0
    """Prompt tokens the server reused from its prefix cache (vLLM's `usage.prompt_tokens_details`)."""
    extra: dict[str, Any] = field(default_factory=dict)


class BackendUnavailable(Exception):
    """The model server is down, overloaded or too slow: the caller may retry later (503)."""

    def __init__(self, message: str, *, retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class BackendRejected(Exception):
    """The model server refused the request itself (a 4xx): a configuration problem, not retryable."""

    def __init__(self, message: str, *, status: int) -> None:
        super().__init__(message)
        self.status = status


class VLMBackend(Protocol):
    """One model call; implementations never parse answers (the service does) and raise only the two above."""

    name: str

    async def complete(self, call: ChatCall) -> Reply: ...

    async def ready(self) -> tuple[bool, str]:
        """(ready, detail) for /readyz."""
        ...

    async def aclose(self) -> None: ...


__all__ = ["BackendRejected", "BackendUnavailable", "ChatCall", "Constraint", "ImagePart", "Message", "Reply",
           "VLMBackend"]
