"""`python -m tab_vision check` on the tiny checkpoints: every backend passes, and each way a user's folder can be
wrong fails with its one-line reason and a non-zero exit."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import pytest

from tab_sim.mini_scene import MINI_ID
from tab_vision.check import main

pytest_plugins = ["tests.utils.fake_hub"]

BACKENDS = ("sam3", "sam3_tracker", "sam", "groundingdino")


@pytest.fixture
def point_env(monkeypatch: pytest.MonkeyPatch, tiny_dirs: dict[str, Path], mini_root: Path) -> None:
    """The environment a user sets: data root, backends and their folders, offline, on CPU."""
    monkeypatch.setenv("TAB_DATA_DIR", str(mini_root))
    monkeypatch.setenv("TAB_VISION_DEVICE", "cpu")
    for name in BACKENDS:
        monkeypatch.setenv(f"TAB_VISION_{name.upper()}_MODEL", str(tiny_dirs[name]))


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str], dict[str, object]]:
    code = main(argv)
    lines = capsys.readouterr().out.strip().splitlines()
    return code, lines[:-1], json.loads(lines[-1])


def test_every_backend_passes_on_a_registered_frame(
    point_env: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, lines, report = _run(["--backends", ",".join(BACKENDS), "--scene", MINI_ID, "--frame", "0",
                                "--out", str(tmp_path)], capsys)
    assert code == 0 and report["ok"] is True and len(lines) == len(BACKENDS)
    for name, line in zip(BACKENDS, lines, strict=True):
        assert line.startswith(f"ok   {name}: ") and " ms/frame, " in line and "cpu float32" in line
        entry = report["backends"][name]
        assert entry["device"] == "cpu" and entry["dtype"] == "float32" and entry["peak_mib"] > 0
        assert entry["results"] >= 1 and entry["ms_per_frame"] > 0
        picture = cv2.imread(entry["picture"])
        assert picture is not None and picture.shape == (240, 320, 3)


def _without(name: str) -> Callable[[Path], None]:
    return lambda folder: (folder / name).unlink()


def _processor_class(value: str) -> Callable[[Path], None]:
    def edit(folder: Path) -> None:
        path = folder / "processor_config.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), "processor_class": value}))

    return edit


@pytest.mark.parametrize(("edit", "reason"), [
    (_without("model.safetensors"), "missing files: no weights (model.safetensors / pytorch_model.bin) in "),
    (_without("config.json"), "missing files: no config.json in "),
    (_without("processor_config.json"), "missing files: no processor_config.json or preprocessor_config.json in "),
    (_processor_class("GroundingDinoProcessor"), "wrong processor: "),
])
def test_a_broken_folder_fails_with_its_reason(
    point_env: None, tiny_dirs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str], edit: Callable[[Path], None], reason: str,
) -> None:
    folder = tmp_path / "sam3"
    shutil.copytree(tiny_dirs["sam3"], folder)
    edit(folder)
    monkeypatch.setenv("TAB_VISION_SAM3_TRACKER_MODEL", str(folder))
    code, lines, report = _run(["--backends", "sam3_tracker", "--scene", MINI_ID, "--out", str(tmp_path)], capsys)
    assert code == 1 and report["ok"] is False
    (line,) = lines
    assert line.startswith(f"FAIL sam3_tracker: {reason}") and str(folder) in line


def test_the_wrong_checkpoint_for_a_backend_fails(
    point_env: None, tiny_dirs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("TAB_VISION_SAM_MODEL", str(tiny_dirs["sam3"]))
    code, lines, _ = _run(["--backends", "sam", "--scene", MINI_ID, "--out", str(tmp_path)], capsys)
    assert code == 1 and lines == [
        f"FAIL sam: wrong checkpoint: {tiny_dirs['sam3']} holds a 'sam3_video' model; sam loads sam checkpoints "
        f"(such as facebook/sam-vit-base)"]


def test_a_gated_repository_without_a_token_fails(
    point_env: None, gated_hub: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("TAB_VISION_SAM3_MODEL", "facebook/sam3")
    code, lines, _ = _run(["--backends", "sam3", "--scene", MINI_ID, "--out", str(tmp_path)], capsys)
    assert code == 1 and lines == [
        "FAIL sam3: facebook/sam3 is a gated repository: accept its licence on https://huggingface.co/facebook/sam3 "
        "and set HF_TOKEN to a token of that account (or download it and point at the folder)"]


def test_no_registered_scene_fails(point_env: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("TAB_DATA_DIR", str(tmp_path))
    code, lines, report = _run(["--backends", "sam"], capsys)
    assert code == 1 and report["ok"] is False
    assert lines == [f"FAIL vision: no registered scene under TAB_DATA_DIR={tmp_path}: register one (POST /v1/scenes "
                     f"on the agent) or pass --scene"]
