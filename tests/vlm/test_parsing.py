"""Replies as real VLMs write them (Qwen2.5/3-VL, GPT-4o, LLaVA, Ollama models) -> typed answers, never exceptions."""

from __future__ import annotations

from typing import Any

import pytest

from tab_vlm.parsing import MarkAnswer, ScoreAnswer, parse_answer

YES_NO: list[tuple[str, str, bool | None]] = [
    ("yes", "ok", True),
    ("No", "ok", False),
    ("YES", "ok", True),
    ("Yes.", "ok", True),
    ("**NO**", "ok", False),
    ('"yes"', "ok", True),
    ("yes<|im_end|>", "ok", True),
    ("<think>The chair is red and next to the table, so yes.</think>\nyes", "ok", True),
    ("Yes, the image shows a brown chair next to a white table.", "ok", True),
    ("No. There is no sofa visible in this frame.", "ok", False),
    ("The answer is: no", "ok", False),
    ("After checking every object, my answer is YES", "ok", True),
    ('```json\n{"answer": "yes"}\n```', "ok", True),
    ('{"is_present": false}', "ok", False),
    ("There is a chair, but the table is missing.\nNO", "ok", False),
    ("eyes", "unparseable", None),
    ("The eyes of the teddy bear are visible.", "unparseable", None),
    ("Nope, nothing like that here", "unparseable", None),
    ("", "unparseable", None),
    ("I cannot tell yes or no from this image", "unparseable", None),
    ("Notably, the scene shows a kitchen.", "unparseable", None),
]


@pytest.mark.parametrize(("reply", "status", "value"), YES_NO)
def test_yes_no_replies(reply: str, status: str, value: bool | None) -> None:
    parsed = parse_answer("yes_no", reply)
    assert parsed.status == status, parsed.reason
    assert parsed.value == value


SCORES: list[tuple[str, str, ScoreAnswer | None]] = [
    ('{"is_present": true, "score": 4.5}', "ok", ScoreAnswer(True, 4.5)),
    ('```json\n{"is_present": true, "score": 3.2}\n```', "ok", ScoreAnswer(True, 3.2)),
    ('Here is my evaluation:\n{"is_present": true, "score": 5.0}\nThe chair matches well.', "ok",
     ScoreAnswer(True, 5.0)),
    ('{"is_present": true, "score": 2.5,}', "ok", ScoreAnswer(True, 2.5)),
    ("{is_present: true, score: 4}", "ok", ScoreAnswer(True, 4.0)),
    ("{'is_present': True, 'score': 1.5}", "ok", ScoreAnswer(True, 1.5)),
    ('{"is_present": "true", "score": "3.5"}', "ok", ScoreAnswer(True, 3.5)),
    ('{"is_present": false, "score": 0.0}', "ok", ScoreAnswer(False, 0.0)),
    ('{"is_present": false, "score": 2.0}', "ok", ScoreAnswer(False, 0.0)),
    ('{"score": 4.0}', "ok", ScoreAnswer(True, 4.0)),
    ('{"is_present": true, "score": 4.0/5}', "ok", ScoreAnswer(True, 4.0)),
    ("Score: 3.5", "ok", ScoreAnswer(True, 3.5)),
    ('{"is_present": true, "score": 7.5}', "invalid", None),
    ('{"is_present": true, "score": -1}', "invalid", None),
    ('{"is_present": true}', "unparseable", None),
    ("The target object is clearly visible.", "unparseable", None),
    ('{"is_present": true, "score": 4.5', "ok", ScoreAnswer(True, 4.5)),
]


@pytest.mark.parametrize(("reply", "status", "value"), SCORES)
def test_score_replies(reply: str, status: str, value: ScoreAnswer | None) -> None:
    parsed = parse_answer("score", reply)
    assert parsed.status == status, parsed.reason
    if status == "ok":
        assert parsed.value == value


MARKS: list[tuple[str, str, Any]] = [
    ("ID: 2", "ok", 2),
    ("ID:3", "ok", 3),
    ("**ID: 1**", "ok", 1),
    ("ID: -1", "ok", None),
    ("-1", "ok", None),
    ("2", "ok", 2),
    ("[2]", "ok", 2),
    ('{"id": 3}', "ok", 3),
    ('```json\n{"ID": "2"}\n```', "ok", 2),
    ("The object in box 1 is a table; the chair next to the window is ID: 3.", "ok", 3),
    ("ID 0 is a lamp and ID 2 is the black chair.\nID: 2", "ok", 2),
    ("None of the annotated objects matches the description. ID: -1", "ok", None),
    ('"ID: 0"', "ok", 0),
    ("<think>0 is a table, 3 is red</think>ID: 3", "ok", 3),
    ("ID: 12", "invalid", 12),
    ("ID: -3", "invalid", -3),
    ("7", "invalid", 7),
    ("ID: 1 or ID: 2", "unparseable", None),
    ("I think it is the red chair.", "unparseable", None),
]


@pytest.mark.parametrize(("reply", "status", "value"), MARKS)
def test_mark_replies(reply: str, status: str, value: Any) -> None:
    parsed = parse_answer("mark", reply, {"allowed_ids": [0, 1, 2, 3]})
    assert parsed.status == status, parsed.reason
    if status == "ok":
        assert parsed.value == MarkAnswer(value)
    if status == "invalid":
        assert parsed.value == value and "not one of the marks shown" in (parsed.reason or "")


PARSES: list[tuple[str, str, str | None]] = [
    ('```json\n{"target_class": "brown wooden chair", "attributes": ["brown", "wooden"], "conditions": '
     '["next to the table"], "scene_feature": "A chair next to a table."}\n```', "ok", "brown wooden chair"),
    ('Sure! Here is the parse:\n{"target_class": "pillow", "attributes": [], "conditions": ["on the bed"], '
     '"scene_feature": "A pillow on a bed."}', "ok", "pillow"),
    ("{target_class: 'lamp', attributes: ['tall'], conditions: [], scene_feature: 'A tall lamp.',}", "ok", "lamp"),
    ('{"target_class": "sofa", "attributes": "grey", "conditions": "by the wall", "scene_features": "A sofa."}',
     "ok", "sofa"),
    ('{"target": "desk", "attributes": [], "conditions": []}', "ok", "desk"),
    ('{"attributes": ["red"], "conditions": []}', "invalid", None),
    ("The target is a chair.", "unparseable", None),
]


@pytest.mark.parametrize(("reply", "status", "target"), PARSES)
def test_parse_query_replies(reply: str, status: str, target: str | None) -> None:
    parsed = parse_answer("parse_query", reply)
    assert parsed.status == status, parsed.reason
    if status == "ok":
        assert parsed.value.target_class == target


def test_parse_query_coerces_strings_to_lists() -> None:
    parsed = parse_answer("parse_query", '{"target_class": "sofa", "attributes": "grey", "conditions": "by the wall"}')
    assert parsed.value.attributes == ["grey"] and parsed.value.conditions == ["by the wall"]


def test_table_is_large_enough() -> None:
    assert len(YES_NO) + len(SCORES) + len(MARKS) + len(PARSES) >= 30
