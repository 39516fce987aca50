"""Seeded error modes: the same (seed, request) always gets the same mistakes, so failures are reproducible."""

from __future__ import annotations

import hashlib
import json
import random
from typing import Any

from tab_sim.vlm.config import GarbleStyle, SimVLMSettings
from tab_sim.vlm.judge import Answer

GARBAGE = (
    "I'm sorry, but I can't determine that from the image provided.",
    "The image shows an indoor room with furniture.",
    "As an AI language model, I need more context to answer.",
    "<|im_start|>assistant",
    "...",
)


def request_rng(seed: int, body: dict[str, Any]) -> random.Random:
    digest = hashlib.sha256(json.dumps([seed, body], sort_keys=True, default=str).encode()).digest()
    return random.Random(int.from_bytes(digest[:8], "big"))


def apply_faults(answer: Answer, settings: SimVLMSettings, rng: random.Random) -> str:
    """Alter the value (wrong yes/no, wrong id, noisy score), then maybe garble the text; draws in a fixed order."""
    flip, wrong_id, noise, garble, style, pick = (rng.random(), rng.random(), rng.gauss(0.0, 1.0), rng.random(),
                                                  rng.random(), rng.random())
    if answer.form in ("yes_no", "YES_NO") and flip < settings.wrong_yes_no_rate:
        answer.value = not answer.value
    if answer.form == "mark" and wrong_id < settings.wrong_mark_rate:
        others = [i for i in [*answer.choices, -1] if i != answer.value]
        answer.value = others[int(pick * len(others))] if others else answer.value
    if answer.form == "score" and answer.value[0] and settings.score_noise > 0:
        answer.value = (True, min(5.0, max(0.1, answer.value[1] + noise * settings.score_noise)))
    text = answer.render()
    if garble >= settings.unparseable_rate:
        return text
    chosen: GarbleStyle = settings.unparseable_style
    styles: tuple[GarbleStyle, ...] = ("garbage", "fenced", "prose")
    if chosen == "mixed":
        chosen = styles[int(style * 3)]
    if chosen == "garbage":
        return GARBAGE[int(pick * len(GARBAGE))]
    if chosen == "fenced":
        return f"```json\n{text}\n```" if not text.startswith("```") else text
    return f"Looking at the image carefully, here is my assessment.\n\n{text}\n\nI hope this helps!"


__all__ = ["GARBAGE", "apply_faults", "request_rng"]
