"""`python -m tab_vlm check`: passes against the simulated VLM on a registered scene; fails with one line (and a
non-zero exit) for a server without image input, a context too small for the image count, a server image limit
below TAB_VLM_MAX_IMAGES, an unreachable server, and in-process checkpoints that are incomplete, wrong or gated."""

from __future__ import annotations

import json
import shutil
import socket
from pathlib import Path

import httpx
import pytest

from tab_sim.checkpoints import save_qwen_vl
from tab_sim.vlm.app import create_app as create_sim_app
from tab_sim.vlm.config import SimVLMSettings
from tab_vlm.backends.openai import OpenAIBackend
from tab_vlm.check import frame_ref, main, run_check
from tab_vlm.config import Settings
from tests.vlm.fake_vllm import FakeVLLM

pytest_plugins = ["tests.utils.fake_hub"]

KINDS = ["parse_query", "scene_filter", "score", "verify_track", "select_mark"]


async def test_every_request_kind_parses_on_the_simulated_vlm(scene_root: Path) -> None:
    settings = Settings(TAB_DATA_DIR=scene_root, base_url="http://sim/v1", model="simulated-vlm")
    sim = create_sim_app(SimVLMSettings(data_dir=scene_root))
    backend = OpenAIBackend(settings, transport=httpx.ASGITransport(sim))
    ok, lines, report = await run_check(settings, backend, *frame_ref(scene_root, None, None))
    await backend.aclose()
    assert ok, lines
    assert [line.split(":")[0] for line in lines] == ["ok   server", *(f"ok   {k}" for k in KINDS)]
    assert report["kinds"]["verify_track"]["images"] == settings.max_images  # the most one call may carry
    assert all(report["kinds"][k]["ok"] for k in KINDS)


@pytest.mark.parametrize(("server", "clip_as_video", "failing", "reason"), [
    (FakeVLLM(multimodal=False), True, ["scene_filter", "score", "verify_track", "select_mark"],
     "the served model does not accept images"),
    # the clip as one video: 23 frames cost 24 x 384 tokens, the candidate 1,200
    (FakeVLLM(max_model_len=8_192), True, ["verify_track"],
     "context too small for 24 image(s): raise the server's --max-model-len"),
    (FakeVLLM(video_limit=0), True, ["verify_track"],
     "the server takes at most 0 video(s) per prompt and the reference clip is sent as one: start vLLM with "
     "--limit-mm-per-prompt '{\"image\": 24, \"video\": 1}'"),
    # the clip as images (TAB_VLM_CLIP_AS_VIDEO=false): 24 full images
    (FakeVLLM(max_model_len=16_384), False, ["verify_track"],
     "context too small for 24 image(s): raise the server's --max-model-len"),
    (FakeVLLM(image_limit=8), False, ["verify_track"],
     "the server takes at most 8 image(s) per prompt and this call has 24: start vLLM with "
     "--limit-mm-per-prompt '{\"image\": 24}'"),
])
async def test_server_refusals_fail_with_their_reason(
    scene_root: Path, server: FakeVLLM, clip_as_video: bool, failing: list[str], reason: str
) -> None:
    settings = Settings(TAB_DATA_DIR=scene_root, base_url="http://vllm/v1", model=server.model,
                        structured_output="structured_outputs", parse_retries=0, clip_as_video=clip_as_video)
    backend = OpenAIBackend(settings, transport=httpx.MockTransport(server))
    ok, lines, report = await run_check(settings, backend, *frame_ref(scene_root, None, None))
    await backend.aclose()
    assert not ok
    failed = {k: v["reason"] for k, v in report["kinds"].items() if not v["ok"]}
    assert sorted(failed) == sorted(failing) and all(reason in r for r in failed.values())
    assert all(f"FAIL {k}: " in "\n".join(lines) for k in failing) and all("\n" not in r for r in failed.values())


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run_main(capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str], dict[str, object]]:
    code = main([])
    lines = capsys.readouterr().out.strip().splitlines()
    return code, lines[:-1], json.loads(lines[-1])


def test_an_unreachable_server_fails(scene_root: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    url = f"http://127.0.0.1:{_closed_port()}/v1"
    monkeypatch.setenv("TAB_DATA_DIR", str(scene_root))
    monkeypatch.setenv("TAB_VLM_BASE_URL", url)
    code, lines, report = _run_main(capsys)
    assert code == 1 and report["ok"] is False and lines == [f"FAIL server: {url} unreachable: ConnectError"]


@pytest.fixture(scope="module")
def qwen3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_qwen_vl(tmp_path_factory.mktemp("qwen") / "qwen3", "qwen3_vl", answer_yes=True)


def _in_process(monkeypatch: pytest.MonkeyPatch, root: Path, model: str) -> None:
    monkeypatch.setenv("TAB_DATA_DIR", str(root))
    monkeypatch.setenv("TAB_VLM_BACKEND", "transformers")
    monkeypatch.setenv("TAB_VLM_MODEL", model)
    monkeypatch.setenv("TAB_VLM_DEVICE", "cpu")
    monkeypatch.setenv("TAB_VLM_PARSE_RETRIES", "0")
    monkeypatch.setenv("TAB_VLM_MAX_IMAGES", "3")


def test_the_in_process_backend_loads_and_an_unparseable_reply_fails(
    scene_root: Path, qwen3: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _in_process(monkeypatch, scene_root, str(qwen3))
    monkeypatch.setenv("TAB_VLM_MAX_TOKENS_PARSE_QUERY", "2")
    monkeypatch.setenv("TAB_VLM_MAX_TOKENS_YES_NO", "1")
    code, lines, report = _run_main(capsys)
    assert lines[0] == f"ok   server: {qwen3} on cpu in float32" and lines[-1].startswith("peak memory ")
    # the tiny model answers "yes" to everything: right for the yes/no kinds, unparseable for the others
    assert lines[1] == "FAIL parse_query: the reply did not parse (unparseable): 'yesyes'"
    assert lines[2].startswith("ok   scene_filter: ") and code == 1 and report["ok"] is False


def _edit_template(folder: Path) -> None:
    (folder / "chat_template.json").unlink()


def _edit_processor(folder: Path) -> None:
    path = folder / "preprocessor_config.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "processor_class": "Qwen2_5_VLProcessor"}))


@pytest.mark.parametrize(("edit", "reason"), [
    (lambda f: (f / "model.safetensors").unlink(), "missing files: no weights"),
    (lambda f: (f / "preprocessor_config.json").unlink(), "missing files: no processor_config.json or "
                                                            "preprocessor_config.json in "),
    (_edit_template, "missing files: no chat template"),
    (_edit_processor, "wrong processor: "),
])
def test_a_broken_checkpoint_fails_with_its_reason(
    scene_root: Path, qwen3: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str], edit: object, reason: str,
) -> None:
    folder = tmp_path / "model"
    shutil.copytree(qwen3, folder)
    edit(folder)
    _in_process(monkeypatch, scene_root, str(folder))
    code, lines, _ = _run_main(capsys)
    (line,) = lines
    assert code == 1 and line.startswith(f"FAIL transformers backend: {reason}") and str(folder) in line


def test_a_gated_repository_without_a_token_fails(
    scene_root: Path, gated_hub: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _in_process(monkeypatch, scene_root, "Qwen/Qwen3-VL-8B-Instruct")
    code, lines, _ = _run_main(capsys)
    assert code == 1 and lines == [
        "FAIL transformers backend: Qwen/Qwen3-VL-8B-Instruct is a gated repository: accept its licence on "
        "https://huggingface.co/Qwen/Qwen3-VL-8B-Instruct and set HF_TOKEN to a token of that account (or download "
        "it and point at the folder)"]
