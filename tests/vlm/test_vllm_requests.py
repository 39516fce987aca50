"""Request shapes for vLLM serving Qwen3-VL, against a stand-in that validates as `vllm serve` does.

The stand-in (tests.vlm.fake_vllm) enforces `--limit-mm-per-prompt` and `--max-model-len`, refuses images for
a text-only model with vLLM's messages, and records each body, so the tests check what reaches the server:
image count, pixels per image, the structured-output field names of vLLM >= 0.12 (`structured_outputs.choice`
/ `.json`), and a one-line reason when the server refuses.
"""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from tab_common.errors import ServiceError
from tab_schemas.vlm import FrameImage, ParsedQuery, ScoreRequest, VerifyTrackRequest
from tab_vlm.backends.openai import OpenAIBackend
from tab_vlm.config import Settings
from tab_vlm.images import ImageLoader
from tab_vlm.service import VLMService
from tests.vlm.conftest import write_frames
from tests.vlm.fake_vllm import FakeVLLM

PARSED = ParsedQuery(target_class="chair", scene_feature="A chair.")


@pytest.fixture(scope="module")
def frames_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Twelve 1296x968 JPEG frames (the ScanNet colour size)."""
    return write_frames(tmp_path_factory.mktemp("frames"), 12, (968, 1296), "{:05d}.jpg")


def _service(root: Path, server: FakeVLLM, **overrides: Any) -> VLMService:
    # the clip as images (TAB_VLM_CLIP_AS_VIDEO=false): these tests are about image counts and pixel budgets;
    # the video form is checked in tests/vlm/test_check.py and tests/vlm/test_prompts.py
    overrides.setdefault("clip_as_video", False)
    settings = Settings(TAB_DATA_DIR=root, model="Qwen/Qwen3-VL-8B-Instruct", structured_output="structured_outputs",
                        parse_retries=0, **overrides)
    backend = OpenAIBackend(settings, transport=httpx.MockTransport(server))
    images = ImageLoader(root, max_pixels=settings.max_pixels, quality=90, cache_size=16)
    return VLMService(settings, backend, images)


def _verify(clip: int) -> VerifyTrackRequest:
    return VerifyTrackRequest(query="the chair", parsed=PARSED,
                              reference_clip=[FrameImage(frame=i, image=f"{i:05d}.jpg", box_xyxy=[10, 10, 300, 300])
                                              for i in range(clip)],
                              candidate=FrameImage(frame=11, image="00011.jpg"))


def _image_sizes(body: dict[str, Any]) -> list[tuple[int, int]]:
    sizes = []
    for message in body["messages"]:
        for part in message["content"] if isinstance(message["content"], list) else []:
            if part["type"] == "image_url":
                data = base64.b64decode(part["image_url"]["url"].split(",", 1)[1])
                img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
                sizes.append((img.shape[1], img.shape[0]))
    return sizes


async def test_clip_and_candidate_within_the_image_limit_and_pixel_budget(frames_root: Path) -> None:
    server = FakeVLLM(image_limit=9)
    service = _service(frames_root, server, max_pixels=640 * 480, max_images=9)
    out = await service.verify_track(_verify(8))
    assert out.status == "ok" and out.answer is True
    (body,) = server.bodies
    sizes = _image_sizes(body)
    assert len(sizes) == 9 and all(w * h <= 640 * 480 for w, h in sizes)
    assert sizes[0] == (641, 479)  # aspect kept, downscaled to the budget
    assert body["structured_outputs"] == {"choice": ["YES", "NO"]} and body["temperature"] == 0.0


async def test_json_answers_use_structured_outputs_json_with_the_score_schema(frames_root: Path) -> None:
    server = FakeVLLM()
    service = _service(frames_root, server)
    out = await service.score(ScoreRequest(query="the chair", parsed=PARSED,
                                           frames=[FrameImage(frame=0, image="00000.jpg")]))
    assert out.results[0].status == "ok" and out.results[0].score == 4.0
    schema = server.bodies[0]["structured_outputs"]["json"]
    assert set(schema["properties"]) == {"is_present", "score"} and "response_format" not in server.bodies[0]
    assert _image_sizes(server.bodies[0]) == [(1296, 968)]  # within the default budget: sent untouched


async def test_a_call_above_max_images_is_refused_before_the_server(frames_root: Path) -> None:
    server = FakeVLLM()
    service = _service(frames_root, server, max_images=4)
    with pytest.raises(ServiceError) as err:
        await service.verify_track(_verify(8))
    assert err.value.code == "too_many_images" and err.value.status_code == 422
    assert err.value.details == {"images": 9, "max_images": 4} and server.bodies == []


@pytest.mark.parametrize(("server", "reason"), [
    (FakeVLLM(image_limit=4), "--limit-mm-per-prompt '{\"image\": 9}'"),
    (FakeVLLM(max_model_len=8192), "context too small for 9 image(s): raise the server's --max-model-len"),
    (FakeVLLM(multimodal=False), "the served model does not accept images"),
])
async def test_server_refusals_say_what_to_change(frames_root: Path, server: FakeVLLM, reason: str) -> None:
    service = _service(frames_root, server)
    with pytest.raises(ServiceError) as err:
        await service.verify_track(_verify(8))
    assert err.value.code == "vlm_rejected" and err.value.details == {"upstream_status": 400}
    assert reason in str(err.value) and "\n" not in str(err.value)
    assert len(server.bodies) == 1  # a refusal that is not about structured output is not retried unconstrained
