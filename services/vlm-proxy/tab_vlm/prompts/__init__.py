"""The paper's prompts as Jinja2 templates (package resources), rendered with StrictUndefined.

Each kind has `<kind>.system.j2` and `<kind>.user.j2` made of named blocks; a deployment overrides one block
with a same-named template in `TAB_VLM_PROMPTS_DIR` that does `{% extends "tab_vlm/<name>" %}` (ours).
In a user template, each `[[IMAGE]]` line is where the next image goes, so the template (not the code) decides
how text and images interleave.
"""

from __future__ import annotations

import json
import re
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from jinja2 import (
    ChoiceLoader,
    Environment,
    FileSystemLoader,
    PackageLoader,
    PrefixLoader,
    StrictUndefined,
    Undefined,
    UndefinedError,
)

from tab_schemas.vlm import PromptLayout
from tab_vlm.backends.base import ImagePart, Message, VideoPart

PromptKind = Literal["parse_query", "scene_filter", "score", "verify_track", "select_mark"]
PROMPT_KINDS: tuple[PromptKind, ...] = ("parse_query", "scene_filter", "score", "verify_track", "select_mark")
#: The judgments whose prompts open with the frame's image: in the shared-prefix layout their instructions all go
#: into the one shared system prompt, so that none of them is prefilled again for a frame or a job.
SHARED_PREFIX_KINDS: tuple[PromptKind, ...] = ("scene_filter", "score")
IMAGE_SLOT = "[[IMAGE]]"
VIDEO_SLOT = "[[VIDEO]]"

MARKERS: dict[PromptKind, str] = {
    "parse_query": "You are working on a 3D visual grounding task.",
    "scene_filter": "You are a strict visual verification assistant.",
    "score": "You are a visual filtering assistant.",
    "verify_track": "You are an expert in Video Object Tracking and Visual Re-Identification.",
    "select_mark": "You are an expert who identifies objects in annotated scenes.",
}
"""Opening line of each system prompt: stable phrases the simulated VLM recognises our prompts by."""


class PromptError(RuntimeError):
    """A template does not fit its call (a missing variable, wrong number of image slots): a deployment bug."""


@lru_cache(maxsize=8)
def environment(override_dir: Path | None = None) -> Environment:
    package = PackageLoader("tab_vlm", "prompts")
    loaders: list[Any] = [PrefixLoader({"tab_vlm": package}), package]
    if override_dir is not None:
        loaders.insert(0, FileSystemLoader(str(override_dir)))
    env = Environment(
        loader=ChoiceLoader(loaders), undefined=StrictUndefined, autoescape=False, keep_trailing_newline=False
    )
    env.filters["tojson"] = _tojson
    return env


def _tojson(value: Any) -> str:
    """JSON as the model should read it (no HTML escaping); an undefined variable fails with its name."""
    if isinstance(value, Undefined):
        value._fail_with_undefined_error()
    return json.dumps(value, ensure_ascii=False)


def render_text(name: str, override_dir: Path | None = None, **variables: Any) -> str:
    """Render one template; a variable it needs but was not given is a `PromptError` (StrictUndefined)."""
    try:
        return environment(override_dir).get_template(name).render(**variables).strip()
    except UndefinedError as exc:
        raise PromptError(f"{name}: {exc}") from exc


def build_messages(
    kind: PromptKind, images: list[ImagePart], *, override_dir: Path | None = None,
    layout: PromptLayout = "per_tool", video: VideoPart | None = None, **variables: Any
) -> tuple[Message, ...]:
    """System + user messages of `kind`; the user template's image slots take `images` in order, its video slot
    (at most one) takes `video`.

    With `layout="shared_prefix"` and a user template that opens with its image, the system message is the one
    shared by every judgment of `SHARED_PREFIX_KINDS`, holding all their system texts (rendered without request
    variables, so it is the same for every request); the user message names the task after the image
    (tab_schemas.vlm.PromptLayout).
    """
    system = render_text(f"{kind}.system.j2", override_dir, **variables)
    user = render_text(f"{kind}.user.j2", override_dir, as_video=video is not None, **variables)
    pieces = re.split(f"({re.escape(IMAGE_SLOT)}|{re.escape(VIDEO_SLOT)})", user)
    slots = pieces[1::2]
    if slots.count(IMAGE_SLOT) != len(images) or slots.count(VIDEO_SLOT) != (video is not None):
        raise PromptError(f"{kind}.user.j2 has {slots.count(IMAGE_SLOT)} image and {slots.count(VIDEO_SLOT)} video "
                          f"slots for {len(images)} images and {int(video is not None)} video")
    media = iter(images)
    parts: list[str | ImagePart | VideoPart] = []
    for i, piece in enumerate(pieces):
        if i % 2 == 0:
            if piece.strip():
                parts.append(piece.strip("\n"))
        elif piece == IMAGE_SLOT:
            parts.append(next(media))
        elif video is not None:
            parts.append(video)
    if layout == "shared_prefix" and kind in SHARED_PREFIX_KINDS and parts and isinstance(parts[0], ImagePart):
        return (Message("system", (shared_system(override_dir),)),
                Message("user", (parts[0], task_line(kind), *parts[1:])))
    return Message("system", (system,)), Message("user", tuple(parts))


def shared_system(override_dir: Path | None = None) -> str:
    """The shared-prefix layout's system prompt: every `SHARED_PREFIX_KINDS` judgment's instructions."""
    tasks = {kind: render_text(f"{kind}.system.j2", override_dir) for kind in SHARED_PREFIX_KINDS}
    return render_text("shared.system.j2", override_dir, tasks=tasks)


def task_line(kind: PromptKind) -> str:
    """What follows the image in the shared-prefix layout: the task asked of it, by its name in the system prompt."""
    return f'Task "{kind}".'


__all__ = [
    "IMAGE_SLOT",
    "MARKERS",
    "PROMPT_KINDS",
    "SHARED_PREFIX_KINDS",
    "VIDEO_SLOT",
    "PromptError",
    "PromptKind",
    "build_messages",
    "environment",
    "render_text",
    "shared_system",
    "task_line",
]
