"""Answers from ground truth: what a perfect VLM would say to each of the vlm-proxy's prompts.

The target comes from the raw query (matched against the scenes' queries.json) or, for an unknown query, from the
class name; frames are identified by image content; boxes given in the text are mapped to ground-truth instances.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Literal

from tab_schemas.groundtruth import ReferringQuery
from tab_sim.vlm.config import SimVLMSettings
from tab_sim.vlm.knowledge import FrameMatch, SimKnowledge, normalise_text
from tab_sim.vlm.reading import ReadRequest, ShownImage, UnreadableRequest

AnswerForm = Literal["yes_no", "YES_NO", "score", "mark", "json"]


@dataclass
class Answer:
    """A typed answer (so error modes can alter the value) and its canonical rendering."""

    form: AnswerForm
    value: Any
    choices: list[int] = field(default_factory=list)

    def render(self) -> str:
        if self.form == "yes_no":
            return "yes" if self.value else "no"
        if self.form == "YES_NO":
            return "YES" if self.value else "NO"
        if self.form == "score":
            present, score = self.value
            return json.dumps({"is_present": present, "score": round(score, 1)})
        if self.form == "mark":
            return f"ID: {self.value}"
        return "```json\n" + json.dumps(self.value) + "\n```"


@dataclass
class Target:
    scene_id: str | None
    object_ids: set[int]
    anchor_ids: list[int]
    label: str | None
    query: ReferringQuery | None


class Oracle:
    def __init__(self, knowledge: SimKnowledge, settings: SimVLMSettings) -> None:
        self.k = knowledge
        self.s = settings

    def answer(self, req: ReadRequest) -> Answer:
        if req.kind == "parse_query":
            return Answer("json", self._parse_query(req))
        if not req.images:
            raise UnreadableRequest(f"a {req.kind} prompt needs at least one image")
        query = self.k.find_query(req.query) if req.query else None
        frames = [self._identify(img, query.scene_id if query else None) for img in req.images]
        target = self._target(req, query, frames[0].scene_id if frames[0] else None)
        if req.kind == "scene_filter":
            return Answer("yes_no", self._visible(target, frames[0]) and self._anchors_visible(target, frames[0]))
        if req.kind == "score":
            return Answer("score", self._score(target, frames[0]))
        if req.kind == "verify_track":
            return Answer("YES_NO", self._verify(target, req.images, frames))
        return self._select_mark(req, target, frames[0])

    def _identify(self, image: ShownImage, scene_id: str | None) -> FrameMatch | None:
        return self.k.identify_frame(image.rgb, scene_id)

    def _target(self, req: ReadRequest, query: ReferringQuery | None, scene_id: str | None) -> Target:
        if query is not None:
            label = self.k.object(query.scene_id, query.object_id).label
            return Target(query.scene_id, {query.object_id}, list(query.anchor_ids), label, query)
        label = self._label_in(req, scene_id)
        ids = {o.id for o in self.k.objects_of_class(scene_id, label)} if scene_id and label else set()
        return Target(scene_id, ids, [], label, None)

    def _label_in(self, req: ReadRequest, scene_id: str | None) -> str | None:
        """The longest ground-truth class name named in the parsed target (or else the query), word-aligned."""
        text = " " + normalise_text(str((req.parsed or {}).get("target_class") or req.query or "")) + " "
        scenes = [scene_id] if scene_id else [s.scene_id for s in self.k.scenes()]
        labels = {o.label for sid in scenes for o in self.k.ground_truth(sid).objects}
        named = [lab for lab in labels if f" {normalise_text(lab)} " in text or f" {normalise_text(lab)}s " in text]
        return max(named, key=len, default=None)

    def _parse_query(self, req: ReadRequest) -> dict[str, Any]:
        query = self.k.find_query(req.query) if req.query else None
        if query is not None:
            return {"target_class": query.target_class, "attributes": query.attributes,
                    "conditions": query.conditions, "scene_feature": query.scene_feature}
        label = self._label_in(req, None) or (normalise_text(req.query or "object").split() or ["object"])[-1]
        return {"target_class": label, "attributes": [], "conditions": [], "scene_feature": req.query or ""}

    def _pixels(self, target: Target, frame: FrameMatch | None, ids: set[int] | None = None) -> int:
        if frame is None or frame.scene_id != target.scene_id:
            return 0
        return max((self.k.pixel_count(frame.scene_id, frame.frame, i) for i in (ids or target.object_ids)), default=0)

    def _shown(self, target: Target, frame: FrameMatch | None, ids: set[int]) -> bool:
        """Any of `ids` is in the frame's ground-truth visible list (visible.json)."""
        if frame is None or frame.scene_id != target.scene_id:
            return False
        return bool(ids & set(self.k.visible(frame.scene_id, frame.frame)))

    def _visible(self, target: Target, frame: FrameMatch | None) -> bool:
        return self._shown(target, frame, target.object_ids)

    def _anchors_visible(self, target: Target, frame: FrameMatch | None) -> bool:
        return all(self._shown(target, frame, {a}) for a in target.anchor_ids)

    def _score(self, target: Target, frame: FrameMatch | None) -> tuple[bool, float]:
        """The paper's scale: absent 0; context missing 1.0; a same-class distractor only 2.0; else 3..5 by size."""
        if not self._visible(target, frame):
            if target.query is not None and target.scene_id and target.label:
                others = {o.id for o in self.k.objects_of_class(target.scene_id, target.label)} - target.object_ids
                if self._shown(target, frame, others):
                    return True, 2.0
            return False, 0.0
        if not self._anchors_visible(target, frame):
            return True, 1.0
        fraction = min(1.0, self._pixels(target, frame) / self.s.clear_pixels)
        return True, round(3.0 + 2.0 * fraction, 1)

    def _to_colour(self, box: list[float], scene_id: str, shown_width: int) -> list[float]:
        """Box in shown-image pixels -> colour-image pixels of the registered frame."""
        width = self.k.scene(scene_id).color_intrinsics.width
        return [v * width / shown_width for v in box]

    def _verify(self, target: Target, images: list[ShownImage], frames: list[FrameMatch | None]) -> bool:
        """Re-identify the instance boxed in the reference frames; YES iff it is visible in the candidate."""
        boxed: list[int] = []
        for image, frame in zip(images[:-1], frames[:-1], strict=True):
            if image.box is not None and frame is not None:
                colour = self._to_colour(image.box, frame.scene_id, image.rgb.shape[1])
                found = self.k.instance_in_box(frame.scene_id, frame.frame, colour)
                if found is not None:
                    boxed.append(found)
        ids = {max(set(boxed), key=boxed.count)} if boxed else target.object_ids
        candidate = frames[-1]
        if candidate is None or not ids:
            return False
        return max(self.k.pixel_count(candidate.scene_id, candidate.frame, i) for i in ids) >= self.s.min_pixels

    def _select_mark(self, req: ReadRequest, target: Target, frame: FrameMatch | None) -> Answer:
        ids = sorted(req.marks)
        if ids == [0]:
            return Answer("mark", 0, ids)
        if frame is not None and frame.scene_id == target.scene_id:
            for mark_id in ids:
                shown_width = req.shown_size[0] if req.shown_size else req.images[0].rgb.shape[1]
                box = self._to_colour(req.marks[mark_id], frame.scene_id, shown_width)
                if self.k.instance_in_box(frame.scene_id, frame.frame, box) in target.object_ids:
                    return Answer("mark", mark_id, ids)
        return Answer("mark", -1, ids)


__all__ = ["Answer", "Oracle", "Target"]
