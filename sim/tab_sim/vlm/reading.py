"""Read an OpenAI chat request the way the simulated VLM needs it: which prompt, which images, which boxes.

The vlm-proxy's templates render the raw query as `Query (verbatim, JSON string): "..."`, the parsed query as
JSON, boxes as `target box ...: [x1, y1, x2, y2]` before each reference image and marks as `ID n: box [...]`,
with the shown image size (`in pixels of the WxH ...`). Those phrases are this module's whole interface.
"""

from __future__ import annotations

import base64
import json
import re
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import cv2
import numpy as np

SimKind = Literal["parse_query", "scene_filter", "score", "verify_track", "select_mark", "planner"]

MARKERS: dict[SimKind, str] = {
    "parse_query": "You are working on a 3D visual grounding task.",
    "scene_filter": "You are a strict visual verification assistant.",
    "score": "You are a visual filtering assistant.",
    "verify_track": "You are an expert in Video Object Tracking and Visual Re-Identification.",
    "select_mark": "You are an expert who identifies objects in annotated scenes.",
}
"""The opening phrases of the vlm-proxy's system prompts (a test pins them to the templates)."""

_QUERY = re.compile(r"Query \(verbatim, JSON string\): (\".*?(?<!\\)\")")
_PARSED = re.compile(r"Parsed query \(JSON\): (\{.*\})")
_SIZE = re.compile(r"in pixels of the (\d+)x(\d+)")
_TARGET_BOX = re.compile(r"target box[^\n]*?\[([-\d.,\s]+)\]")
_MARK = re.compile(r"^ID (\d+): box \[([^\]]+)\]", re.MULTILINE)


SHARED_SYSTEM_MARKER = "You are the visual judge of a 3D visual grounding agent."
"""Opening of the vlm-proxy's shared system prompt (every image-first judgment's instructions): the user message
names the task right after the first image (`Task "<kind>".`)."""
_TASK = re.compile(r'^Task "(\w+)"\.')


def _kind_after_first_image(messages: list[dict[str, Any]]) -> SimKind:
    """The shared-prefix layout: the kind is named by the text part right after the user message's image."""
    for message in messages:
        parts = message.get("content")
        if message.get("role") != "user" or not isinstance(parts, list) or len(parts) < 2:
            continue
        if parts[0].get("type") == "image_url" and parts[1].get("type") == "text":
            named = _TASK.match(str(parts[1].get("text", "")))
            if named and named.group(1) in ("scene_filter", "score"):
                return cast(SimKind, named.group(1))
    raise UnreadableRequest("a shared-prefix request must name its judgment right after the image")


class UnreadableRequest(ValueError):
    """The request is not something the simulated VLM can answer (400)."""


@dataclass
class ShownImage:
    """An image of the request, decoded to RGB, with the target box given just before it (shown pixels)."""

    rgb: np.ndarray
    box: list[float] | None = None


@dataclass
class ReadRequest:
    kind: SimKind
    text: str
    images: list[ShownImage] = field(default_factory=list)
    query: str | None = None
    parsed: dict[str, Any] | None = None
    marks: dict[int, list[float]] = field(default_factory=dict)
    shown_size: tuple[int, int] | None = None
    plain_messages: list[dict[str, str]] = field(default_factory=list)
    """Text-only view for the planner policy: [{'role': ..., 'content': ...}]."""


def _decode(url: str) -> np.ndarray:
    if not url.startswith("data:") or "," not in url:
        raise UnreadableRequest("images must be base64 data URLs")
    return _decode_jpeg(url.split(",", 1)[1])


def _decode_video(url: str) -> list[np.ndarray]:
    """A `video/jpeg` data URL: comma-separated base64 JPEG frames (vLLM's form of a frame list)."""
    if not url.startswith("data:video/jpeg;base64,"):
        raise UnreadableRequest("videos must be video/jpeg data URLs of base64 JPEG frames")
    return [_decode_jpeg(frame) for frame in url.split(",")[1:]]


def _decode_jpeg(b64: str) -> np.ndarray:
    data = base64.b64decode(b64)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise UnreadableRequest("an image could not be decoded")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def read_request(messages: list[dict[str, Any]]) -> ReadRequest:
    """Classify by the system prompt and collect images (in order) with the box named before each."""
    system = " ".join(m["content"] for m in messages if m.get("role") == "system" and isinstance(m["content"], str))
    kind: SimKind
    if system.startswith(SHARED_SYSTEM_MARKER):  # it quotes several judgments' instructions: the task is named
        kind = _kind_after_first_image(messages)
    else:
        kind = next((k for k, marker in MARKERS.items() if marker in system), "planner")
    texts: list[str] = []
    images: list[ShownImage] = []
    plain: list[dict[str, str]] = []
    pending_box: list[float] | None = None
    pending_boxes: list[list[float]] = []
    for message in messages:
        content = message.get("content")
        parts = [{"type": "text", "text": content}] if isinstance(content, str) else (content or [])
        message_text: list[str] = []
        for part in parts:
            if part.get("type") == "text":
                text = part.get("text", "")
                message_text.append(text)
                boxes = _TARGET_BOX.findall(text)
                pending_box = _floats(boxes[-1]) if boxes else pending_box
                pending_boxes += [_floats(b) for b in boxes]
            elif part.get("type") == "image_url":
                images.append(ShownImage(_decode(part["image_url"]["url"]), pending_box))
                pending_box, pending_boxes = None, []
            elif part.get("type") == "video_url":
                # the boxes listed before a video belong to its frames, in order
                frames = _decode_video(part["video_url"]["url"])
                boxes_for = pending_boxes if len(pending_boxes) == len(frames) else [None] * len(frames)
                images += [ShownImage(rgb, box) for rgb, box in zip(frames, boxes_for, strict=True)]
                pending_box, pending_boxes = None, []
        texts.append("\n".join(message_text))
        plain.append({"role": str(message.get("role")), "content": "\n".join(message_text)})
    text = "\n".join(texts)
    query_match = _QUERY.search(text)
    parsed_match = _PARSED.search(text)
    size = _SIZE.search(text)
    return ReadRequest(
        kind=kind,
        text=text,
        images=images,
        query=json.loads(query_match.group(1)) if query_match else None,
        parsed=json.loads(parsed_match.group(1)) if parsed_match else None,
        marks={int(i): _floats(b) for i, b in _MARK.findall(text)},
        shown_size=(int(size.group(1)), int(size.group(2))) if size else None,
        plain_messages=plain,
    )


__all__ = ["MARKERS", "ReadRequest", "ShownImage", "SimKind", "UnreadableRequest", "read_request"]
