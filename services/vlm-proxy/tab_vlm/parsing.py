"""Replies of real VLMs into typed answers: one parser per answer kind, in a registry (as vLLM's tool parsers).

A parser never raises: it returns `Parsed` with status 'ok' and a value, 'invalid' (well-formed but not allowed,
e.g. an id that was not shown) or 'unparseable' (no answer found), with a reason the retry message quotes.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import json_repair
from pydantic import ValidationError

from tab_schemas.vlm import AnswerStatus, ParsedQuery

AnswerKind = Literal["parse_query", "yes_no", "score", "mark"]


@dataclass(frozen=True)
class Parsed:
    status: AnswerStatus
    value: Any = None
    reason: str | None = None


@dataclass(frozen=True)
class ScoreAnswer:
    is_present: bool
    score: float


@dataclass(frozen=True)
class MarkAnswer:
    """`mark_id` None means the model answered -1 (no candidate matches)."""

    mark_id: int | None


ParseContext = dict[str, Any]
Parser = Callable[[str, ParseContext], Parsed]
PARSERS: dict[str, Parser] = {}


def register(kind: AnswerKind) -> Callable[[Parser], Parser]:
    def deco(fn: Parser) -> Parser:
        PARSERS[kind] = fn
        return fn

    return deco


def parse_answer(kind: AnswerKind, text: str | None, context: ParseContext | None = None) -> Parsed:
    """Dispatch to the kind's parser; an empty reply is unparseable."""
    cleaned = clean_reply(text or "")
    if not cleaned:
        return Parsed("unparseable", reason="the reply was empty")
    return PARSERS[kind](cleaned, context or {})


_THINK = re.compile(r"<think>.*?</think>", re.DOTALL | re.IGNORECASE)
_SPECIAL = re.compile(r"<\|[^|>]{1,40}\|>|</?s>|<eos>|<end_of_turn>")
_FENCE = re.compile(r"```[a-zA-Z0-9_-]*\s*\n?(.*?)```", re.DOTALL)


def clean_reply(text: str) -> str:
    """Drop reasoning blocks (`<think>`), chat special tokens and surrounding space."""
    text = _THINK.sub("", text)
    if "</think>" in text.lower():
        text = text[text.lower().rindex("</think>") + len("</think>"):]
    return _SPECIAL.sub("", text).strip()


def extract_json(text: str) -> Any | None:
    """The first JSON value in a reply: fenced blocks first, then the outermost {...}; repaired by json_repair."""
    candidates = [m.group(1) for m in _FENCE.finditer(text)]
    start, end = text.find("{"), text.rfind("}")
    if start != -1 and end > start:
        candidates.append(text[start:end + 1])
    candidates.append(text)
    for candidate in candidates:
        candidate = candidate.strip()
        if not candidate:
            continue
        try:
            return json.loads(candidate)
        except ValueError:
            pass
        if candidate.startswith(("{", "[")):
            repaired = json_repair.loads(candidate)
            if repaired not in ("", None, [], {}):
                return repaired
    return None


def _as_list(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value] if value.strip() else []
    if isinstance(value, list):
        return [v if isinstance(v, str) else json.dumps(v) for v in value if v not in (None, "")]
    return [str(value)]


_KEY_ALIASES = {"target": "target_class", "target_object": "target_class", "target_phrase": "target_class",
                "scene_features": "scene_feature", "grounding_conditions": "conditions"}


@register("parse_query")
def parse_query_reply(text: str, _: ParseContext) -> Parsed:
    data = extract_json(text)
    if isinstance(data, list) and len(data) == 1:
        data = data[0]
    if not isinstance(data, dict):
        return Parsed("unparseable", reason="no JSON object found")
    data = {_KEY_ALIASES.get(str(k).strip().lower(), str(k).strip().lower()): v for k, v in data.items()}
    feature = data.get("scene_feature")
    try:
        parsed = ParsedQuery(
            target_class=str(data.get("target_class") or "").strip(),
            attributes=_as_list(data.get("attributes")),
            conditions=_as_list(data.get("conditions")),
            scene_feature=" ".join(_as_list(feature)) if feature is not None else "",
        )
    except ValidationError:
        return Parsed("invalid", reason="the JSON object has no non-empty 'target_class'")
    return Parsed("ok", parsed)


_YES = frozenset({"yes", "true", "present", "y"})
_NO = frozenset({"no", "false", "absent", "n"})
_WORD = re.compile(r"\b(yes|no)\b", re.IGNORECASE)
_ANSWER_IS = re.compile(r"\b(?:answer|decision|verdict|output)\b\W{0,5}(?:is\W{0,3})?(yes|no)\b", re.IGNORECASE)


def _bool_word(token: str) -> bool | None:
    token = token.strip().strip("\"'`*_.!,:;()[] \n").lower()
    if token in _YES:
        return True
    if token in _NO:
        return False
    return None


@register("yes_no")
def yes_no_reply(text: str, _: ParseContext) -> Parsed:
    """Whole words only (the reference matched the substring 'yes', so 'eyes' counted)."""
    whole = _bool_word(text)
    if whole is not None:
        return Parsed("ok", whole)
    data = extract_json(text) if ("{" in text or text.startswith('"')) else None
    if isinstance(data, dict):
        for key in ("answer", "is_present", "is_match", "present", "match", "result", "decision"):
            if key in data:
                value = data[key]
                found = value if isinstance(value, bool) else _bool_word(str(value))
                if found is not None:
                    return Parsed("ok", found)
    elif isinstance(data, str | bool):
        found = data if isinstance(data, bool) else _bool_word(data)
        if found is not None:
            return Parsed("ok", found)
    first = _bool_word(text.split(maxsplit=1)[0]) if text.split() else None
    if first is not None:
        return Parsed("ok", first)
    stated = _ANSWER_IS.findall(text)
    if stated:
        return Parsed("ok", stated[-1].lower() == "yes")
    last = _bool_word(text.split()[-1])
    if last is not None:
        return Parsed("ok", last)
    words = {w.lower() for w in _WORD.findall(text)}
    if len(words) == 1:
        return Parsed("ok", words == {"yes"})
    return Parsed("unparseable", reason="no single yes/no answer found" if words else "no 'yes' or 'no' found")


_SCORE_PROSE = re.compile(r"\bscore\b[^0-9\-\n]{0,20}(-?\d+(?:\.\d+)?)(\s*/\s*\d+)?", re.IGNORECASE)
_PRESENT_PROSE = re.compile(r"\bis_present\b\W{0,5}(true|false|yes|no)\b", re.IGNORECASE)


def _to_float(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, str):
        match = re.fullmatch(r"\s*(-?\d+(?:\.\d+)?)\s*(?:/\s*5(?:\.0)?)?\s*", value)
        return float(match.group(1)) if match else None
    return None


@register("score")
def score_reply(text: str, _: ParseContext) -> Parsed:
    """The paper's 0..5 scale; 'absent' forces 0 (its gatekeeper rule); a score outside 0..5 is invalid."""
    data = extract_json(text)
    present: bool | None = None
    score: float | None = None
    if isinstance(data, dict):
        lowered = {str(k).strip().lower(): v for k, v in data.items()}
        raw_present = lowered.get("is_present", lowered.get("present"))
        present = raw_present if isinstance(raw_present, bool) else _bool_word(str(raw_present or ""))
        score = _to_float(lowered.get("score", lowered.get("confidence")))
    if score is None:
        match = _SCORE_PROSE.search(text)
        if match and (match.group(2) is None or match.group(2).replace(" ", "") == "/5"):
            score = float(match.group(1))
        if present is None:
            found = _PRESENT_PROSE.search(text)
            present = _bool_word(found.group(1)) if found else None
    if score is None and present is None:
        return Parsed("unparseable", reason="no JSON object with 'is_present' and 'score' found")
    if present is False:
        return Parsed("ok", ScoreAnswer(False, 0.0))
    if score is None:
        return Parsed("unparseable", reason="'score' is missing")
    if not 0.0 <= score <= 5.0:
        return Parsed("invalid", reason=f"score {score:g} is outside 0..5")
    return Parsed("ok", ScoreAnswer(score > 0.0 if present is None else present, score))


_ID = re.compile(r"\bID\b\s*(?:[:#=]|is)?\s*[\[(]?\s*(-?\d+)", re.IGNORECASE)
_BARE_INT = re.compile(r"[\[(\"'*]*\s*(-?\d+)\s*[\])\"'*.]*")


def _mark_value(value: int, allowed: set[int] | None) -> Parsed:
    if value == -1:
        return Parsed("ok", MarkAnswer(None))
    if value < 0 or (allowed is not None and value not in allowed):
        shown = sorted(allowed) if allowed is not None else []
        return Parsed("invalid", value, reason=f"ID {value} is not one of the marks shown {shown} (or -1)")
    return Parsed("ok", MarkAnswer(value))


@register("mark")
def mark_reply(text: str, context: ParseContext) -> Parsed:
    """'ID: n' (the paper's format), JSON {"id": n} or a bare integer; ids not shown are 'invalid'; -1 is None."""
    allowed: set[int] | None = set(context["allowed_ids"]) if "allowed_ids" in context else None
    bare = _BARE_INT.fullmatch(text)
    if bare:
        return _mark_value(int(bare.group(1)), allowed)
    data = extract_json(text) if "{" in text else None
    if isinstance(data, dict):
        lowered = {str(k).strip().lower(): v for k, v in data.items()}
        for key in ("id", "mark_id", "object_id", "answer"):
            value = lowered.get(key)
            if isinstance(value, int) and not isinstance(value, bool):
                return _mark_value(value, allowed)
            if isinstance(value, str) and re.fullmatch(r"\s*(?:ID\s*:?\s*)?-?\d+\s*", value, re.IGNORECASE):
                return _mark_value(int(re.findall(r"-?\d+", value)[0]), allowed)
    found = [int(v) for v in _ID.findall(text)]
    if not found:
        return Parsed("unparseable", reason="no 'ID: <number>' found")
    if len(set(found)) == 1:
        return _mark_value(found[0], allowed)
    lines = [line for line in text.splitlines() if line.strip()]
    last_line = [int(v) for v in _ID.findall(lines[-1])] if lines else []
    if len(set(last_line)) == 1:
        return _mark_value(last_line[0], allowed)
    return Parsed("unparseable", reason=f"several different IDs in the reply: {sorted(set(found))}")


__all__ = ["PARSERS", "AnswerKind", "MarkAnswer", "Parsed", "ScoreAnswer", "clean_reply", "extract_json",
           "parse_answer", "register"]
