"""Backends behind one Protocol: an OpenAI-compatible HTTP server or Qwen-VL in process."""

from __future__ import annotations

from typing import TYPE_CHECKING

from tab_vlm.backends.base import (
    BackendRejected,
    BackendUnavailable,
    ChatCall,
    Constraint,
    ImagePart,
    Message,
    Reply,
    VLMBackend,
)

if TYPE_CHECKING:
    from tab_vlm.config import Settings


def create_backend(settings: Settings) -> VLMBackend:
    """The backend the settings name; the transformers one is imported only when chosen (torch is optional)."""
    if settings.backend == "transformers":
        from tab_vlm.backends.transformers import TransformersBackend

        return TransformersBackend.load(settings)
    from tab_vlm.backends.openai import OpenAIBackend

    return OpenAIBackend(settings)


__all__ = [
    "BackendRejected",
    "BackendUnavailable",
    "ChatCall",
    "Constraint",
    "ImagePart",
    "Message",
    "Reply",
    "VLMBackend",
    "create_backend",
]
