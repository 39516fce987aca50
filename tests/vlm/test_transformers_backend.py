"""The in-process backend's real code path: tiny random Qwen2.5-VL and Qwen3-VL checkpoints laid out as the
published repositories (chat_template.json, preprocessor_config.json naming the processor), loaded by the backend."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("transformers")
pytest.importorskip("torchvision")

from tab_schemas.vlm import FrameImage, ParsedQuery, SceneFilterRequest
from tab_sim.checkpoints import save_qwen_vl
from tab_vlm.backends import create_backend
from tab_vlm.config import Settings
from tab_vlm.images import ImageLoader
from tab_vlm.service import VLMService


@pytest.fixture(scope="module")
def frame_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    img = np.zeros((240, 320, 3), np.uint8)
    img[60:180, 80:240] = (30, 160, 220)
    cv2.imwrite(str(root / "frame.jpg"), img)
    return root


def _request() -> SceneFilterRequest:
    return SceneFilterRequest(query="the blue box", parsed=ParsedQuery(target_class="blue box", scene_feature="A box."),
                              frames=[FrameImage(frame=0, image="frame.jpg")])


async def _run(model_dir: Path, root: Path, max_tokens: int) -> object:
    settings = Settings(backend="transformers", model=str(model_dir), device="cpu", max_tokens_yes_no=max_tokens,
                        parse_retries=0, TAB_DATA_DIR=root)
    backend = create_backend(settings)
    service = VLMService(settings, backend, ImageLoader(root, max_pixels=settings.max_pixels, quality=90,
                                                        cache_size=8))
    return await service.scene_filter(_request())


@pytest.mark.parametrize("family", ["qwen2_5_vl", "qwen3_vl"])
async def test_tiny_qwen_answers_yes_through_generate(tmp_path: Path, frame_root: Path, family: str) -> None:
    model_dir = save_qwen_vl(tmp_path / family, family, answer_yes=True)
    response = await _run(model_dir, frame_root, max_tokens=1)
    result = response.results[0]
    assert (result.status, result.answer, result.raw) == ("ok", True, "yes")
    assert response.accounting.model_calls == 1 and response.accounting.images == 1
    assert response.accounting.completion_tokens == 1
    assert response.accounting.prompt_tokens > 12  # the image alone expands to 12 <|image_pad|> tokens


async def test_random_qwen_reply_is_parsed_or_reported(tmp_path: Path, frame_root: Path) -> None:
    model_dir = save_qwen_vl(tmp_path / "qwen", "qwen2_5_vl")
    response = await _run(model_dir, frame_root, max_tokens=6)
    result = response.results[0]
    assert result.status in ("ok", "unparseable")
    assert result.raw is not None and response.accounting.completion_tokens >= 1
