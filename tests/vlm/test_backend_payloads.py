"""What the OpenAI-compatible backend sends: images in order, constraints per server kind, and the 400 fallback."""

from __future__ import annotations

import base64
import json
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from tab_vlm.backends.base import ChatCall, Constraint, ImagePart, Message
from tab_vlm.backends.openai import OpenAIBackend, constraint_payload
from tab_vlm.config import Settings
from tab_vlm.images import encode_image, fit_to_budget

SCHEMA = {"type": "object", "properties": {"score": {"type": "number"}}}


def test_json_schema_mode_uses_response_format() -> None:
    body = constraint_payload(Constraint(json_schema=SCHEMA, name="score"), "json_schema")
    assert body == {"response_format": {"type": "json_schema", "json_schema": {"name": "score", "schema": SCHEMA}}}
    choice = constraint_payload(Constraint(choices=("yes", "no")), "json_schema")
    assert choice["response_format"]["json_schema"]["schema"] == {"type": "string", "enum": ["yes", "no"]}


def test_vllm_modes_send_guided_or_structured_outputs_fields() -> None:
    assert constraint_payload(Constraint(choices=("ID: 0", "ID: -1")), "guided_choice") == {
        "guided_choice": ["ID: 0", "ID: -1"]}
    assert constraint_payload(Constraint(json_schema=SCHEMA), "guided_choice") == {"guided_json": SCHEMA}
    assert constraint_payload(Constraint(choices=("yes", "no")), "structured_outputs") == {
        "structured_outputs": {"choice": ["yes", "no"]}}
    assert constraint_payload(Constraint(json_schema=SCHEMA), "structured_outputs") == {
        "structured_outputs": {"json": SCHEMA}}
    assert constraint_payload(Constraint(choices=("yes",)), "none") == {}


async def test_images_are_sent_in_order_and_refused_constraints_are_dropped() -> None:
    seen: list[dict[str, Any]] = []

    def handler(request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content)
        seen.append(body)
        if "response_format" in body:
            return httpx.Response(400, json={"error": {"message": "response_format not supported"}})
        return httpx.Response(200, json={"choices": [{"message": {"content": "yes"}}],
                                         "usage": {"prompt_tokens": 11, "completion_tokens": 1}})

    settings = Settings(api_key="k", model="m", temperature=0.0)
    backend = OpenAIBackend(settings, transport=httpx.MockTransport(handler))
    images = [ImagePart(jpeg=bytes([i]) * 4, width=2, height=2) for i in range(3)]
    call = ChatCall((Message("system", ("sys",)), Message("user", ("clip:", images[0], images[1], "cand:",
                                                                    images[2]))),
                    max_tokens=5, constraint=Constraint(choices=("yes", "no")))
    reply = await backend.complete(call)
    second = await backend.complete(call)
    await backend.aclose()
    assert (reply.text, reply.prompt_tokens, reply.completion_tokens) == ("yes", 11, 1)
    assert second.text == "yes" and len(seen) == 3 and "response_format" not in seen[2]
    content = seen[1]["messages"][1]["content"]
    assert [p["type"] for p in content] == ["text", "image_url", "image_url", "text", "image_url"]
    urls = [p["image_url"]["url"] for p in content if p["type"] == "image_url"]
    assert [base64.b64decode(u.split(",")[1])[0] for u in urls] == [0, 1, 2]
    assert seen[1]["temperature"] == 0.0 and seen[1]["max_tokens"] == 5 and seen[1]["model"] == "m"


async def test_api_key_is_sent_as_bearer() -> None:
    headers: list[str] = []

    def handler(request: httpx.Request) -> httpx.Response:
        headers.append(request.headers.get("authorization", ""))
        return httpx.Response(200, json={"choices": [{"message": {"content": "no"}}]})

    backend = OpenAIBackend(Settings(api_key="secret"), transport=httpx.MockTransport(handler))
    await backend.complete(ChatCall((Message("user", ("q",)),), max_tokens=1))
    await backend.aclose()
    assert headers == ["Bearer secret"]


@pytest.mark.parametrize(("size", "budget", "expected"), [
    ((1296, 968), 1_310_720, (1296, 968)), ((1296, 968), 640 * 480, (641, 479)), ((100, 50), 200, (20, 10))])
def test_fit_to_budget(size: tuple[int, int], budget: int, expected: tuple[int, int]) -> None:
    assert fit_to_budget(*size, budget) == expected


def test_encode_passes_small_jpegs_through_and_downscales_large_ones() -> None:
    img = np.random.default_rng(0).integers(0, 255, (968, 1296, 3), dtype=np.uint8)
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    same = encode_image(jpeg, max_pixels=1_310_720, quality=90)
    assert same.jpeg == jpeg and (same.width, same.height, same.scale) == (1296, 968, 1.0)
    small = encode_image(jpeg, max_pixels=320 * 240, quality=90)
    decoded = cv2.imdecode(np.frombuffer(small.jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape[1] * decoded.shape[0] <= 320 * 240 and (small.width, small.height) == (320, 239)
    assert small.scale == pytest.approx(320 / 1296)
    png = encode_image(cv2.imencode(".png", img)[1].tobytes(), max_pixels=1_310_720, quality=90)
    assert png.jpeg.startswith(b"\xff\xd8") and (png.width, png.height) == (1296, 968)
