"""Templates: the paper's prompts render with StrictUndefined, carry the raw query and boxes, and fit their images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tab_sim.vlm.reading import MARKERS as SIM_MARKERS
from tab_sim.vlm.reading import SHARED_SYSTEM_MARKER, read_request
from tab_vlm.backends.base import ImagePart, VideoPart
from tab_vlm.backends.openai import message_payload
from tab_vlm.prompts import MARKERS, PROMPT_KINDS, PromptError, build_messages, render_text

IMG = ImagePart(jpeg=b"x", width=640, height=480)
PARSED = {"target_class": "brown chair", "attributes": ["brown"], "conditions": ["next to the table"],
          "scene_feature": "A chair next to a table."}
QUERY = 'the brown chair "next to" the table'


def _variables(kind: str) -> dict[str, object]:
    return {
        "parse_query": {"query": QUERY},
        "scene_filter": {"query": QUERY, "parsed": PARSED, "scene_feature": PARSED["scene_feature"]},
        "score": {"query": QUERY, "parsed": PARSED},
        "verify_track": {"query": QUERY, "parsed": PARSED, "reference": [
            {"box_xyxy": [10.0, 20.0, 110.0, 220.0], "width": 640, "height": 480},
            {"box_xyxy": None, "width": 640, "height": 480}]},
        "select_mark": {"query": QUERY, "parsed": PARSED, "width": 640, "height": 480,
                        "marks": [{"id": 0, "box_xyxy": [1.0, 2.0, 3.0, 4.0]}, {"id": 1, "box_xyxy": [5, 6, 7, 8]}]},
    }[kind]


IMAGES = {"parse_query": 0, "scene_filter": 1, "score": 1, "verify_track": 3, "select_mark": 1}


@pytest.mark.parametrize("kind", PROMPT_KINDS)
def test_each_prompt_renders_with_its_marker_and_the_raw_query(kind: str) -> None:
    system, user = build_messages(kind, [IMG] * IMAGES[kind], **_variables(kind))
    assert system.text.startswith(MARKERS[kind])
    assert SIM_MARKERS[kind] == MARKERS[kind], "the simulated VLM recognises prompts by these phrases"
    assert r'"the brown chair \"next to\" the table"' in user.text
    assert user.images == IMAGES[kind]


def test_missing_variable_fails_loudly() -> None:
    with pytest.raises(PromptError, match="parsed"):
        build_messages("score", [IMG], query=QUERY)


def test_image_slots_must_match_images() -> None:
    with pytest.raises(PromptError):
        build_messages("score", [IMG, IMG], **_variables("score"))


def test_boxes_and_marks_are_rendered_as_text() -> None:
    _, user = build_messages("verify_track", [IMG] * 3, **_variables("verify_track"))
    assert "target box [x1, y1, x2, y2] in pixels of the 640x480 frame: [10.0, 20.0, 110.0, 220.0]" in user.text
    assert user.text.count("target box") == 1
    _, user = build_messages("select_mark", [IMG], **_variables("select_mark"))
    assert "ID 0: box [1.0, 2.0, 3.0, 4.0]" in user.text and "ID 1: box [5, 6, 7, 8]" in user.text


def test_paper_rules_are_in_the_prompts() -> None:
    assert 'Treat any mention of "left" or "right" simply as "next to"' in render_text("scene_filter.system.j2")
    assert "5.0: Present, Perfect Match." in render_text("score.system.j2")
    assert "If there is ONLY ONE object annotated (only ID 0 exists), strictly output ID: 0" in render_text(
        "select_mark.system.j2")
    assert "must include 1-2 key adjectives" in render_text("parse_query.system.j2")


def test_one_block_can_be_overridden(tmp_path: Path) -> None:
    (tmp_path / "score.system.j2").write_text(
        '{% extends "tab_vlm/score.system.j2" %}{% block scale %}CUSTOM SCALE{% endblock %}')
    text = render_text("score.system.j2", tmp_path)
    assert "CUSTOM SCALE" in text and text.startswith(MARKERS["score"]) and "Perfect Match" not in text


@pytest.mark.parametrize("kind", ["scene_filter", "score"])
def test_shared_prefix_layout_puts_the_image_before_the_judgment(kind: str) -> None:
    """Every judgment of one frame opens with the same system prompt, holding every such judgment's instructions
    (the paper's text, unchanged), and the same image (a prefix cache reuses them); the task is named after the
    image, and the simulated VLM still recognises it."""

    system, user = build_messages(kind, [IMG], layout="shared_prefix", **_variables(kind))
    assert system.text.startswith(SHARED_SYSTEM_MARKER)
    for shared in ("scene_filter", "score"):
        assert render_text(f"{shared}.system.j2") in system.text
    assert user.parts[0] is IMG and user.parts[1] == f'Task "{kind}".' and MARKERS[kind] not in user.text
    paper_system, paper_user = build_messages(kind, [IMG], **_variables(kind))
    assert paper_system.text.startswith(MARKERS[kind]) and paper_user.parts[0] is IMG
    other = "score" if kind == "scene_filter" else "scene_filter"
    other_system, other_user = build_messages(other, [IMG], layout="shared_prefix",
                                              **_variables(other))
    assert other_system.text == system.text and other_user.parts[0] is IMG
    jpeg = ImagePart(jpeg=cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))[1].tobytes(), width=64, height=48)
    shared = build_messages(kind, [jpeg], layout="shared_prefix", **_variables(kind))
    assert read_request([message_payload(m) for m in shared]).kind == kind


def test_reference_clip_as_one_video_keeps_each_frames_box() -> None:
    """The clip goes in as one `video/jpeg` input after the list of its boxes; the simulated VLM reads the frames
    back in order with the box named for each."""
    jpeg = ImagePart(jpeg=cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))[1].tobytes(), width=64, height=48)
    reference = [{"box_xyxy": [1.0, 2.0, 30.0, 40.0], "width": 64, "height": 48},
                 {"box_xyxy": [5.0, 6.0, 20.0, 30.0], "width": 64, "height": 48}]
    messages = build_messages("verify_track", [jpeg], video=VideoPart((jpeg, jpeg)), query=QUERY, parsed=PARSED,
                              reference=reference)
    payload = [message_payload(m) for m in messages]
    kinds = [p["type"] for p in payload[1]["content"]]
    assert kinds.count("video_url") == 1 and kinds.count("image_url") == 1
    assert kinds.index("video_url") < kinds.index("image_url")
    read = read_request(payload)
    assert read.kind == "verify_track" and [i.box for i in read.images] == [[1.0, 2.0, 30.0, 40.0],
                                                                             [5.0, 6.0, 20.0, 30.0], None]
    with pytest.raises(PromptError):
        build_messages("verify_track", [jpeg, jpeg, jpeg], video=VideoPart((jpeg,)), query=QUERY, parsed=PARSED,
                       reference=reference)


def test_an_unknown_layout_is_refused_by_the_schema() -> None:
    """A hostile `layout` never reaches the templates: the request model refuses it (the API answers 422)."""
    from pydantic import ValidationError

    from tab_schemas.vlm import SceneFilterRequest

    with pytest.raises(ValidationError, match="layout"):
        SceneFilterRequest(query="a chair", parsed=PARSED, frames=[{"frame": 0, "image": "scenes/s/0.jpg"}],
                           layout="../../etc")  # type: ignore[arg-type]
