"""Re-registering a scene with other frames never serves the old frames' cached answers (issue 19, defect 7)."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from tab_scenes.store import load_scene, save_scene
from tab_schemas.vision import SegmentRequest
from tab_sim.mini_scene import MINI_ID, build_mini_scene
from tab_vision.backends.oracle import OracleBackend, OracleConfig
from tab_vision.backends.registry import BackendRegistry
from tab_vision.config import Settings
from tab_vision.service import VisionService

REQUEST = SegmentRequest(scene_id=MINI_ID, frames=[0, 1, 2], prompt="chair", threshold=0.0)


def _service(root: Path) -> VisionService:
    registry = BackendRegistry(Settings(TAB_DATA_DIR=root, backends=[]))
    registry.add(OracleBackend(OracleConfig()))
    return VisionService(root, registry)


def _answers(service: VisionService, use_cache: bool = True) -> list[tuple[bool, list[list[float]]]]:
    response = service.segment(REQUEST.model_copy(update={"use_cache": use_cache}))
    return [(r.cached, [i.box_xyxy for i in r.instances]) for r in response.results]


def test_reordered_frames_are_recomputed(tmp_path: Path) -> None:
    build_mini_scene(tmp_path)
    service = _service(tmp_path)
    before = _answers(service)
    scene = load_scene(tmp_path, MINI_ID)
    reordered = [f.model_copy(update={"index": i}) for i, f in enumerate(reversed(scene.frames))]
    save_scene(tmp_path, scene.model_copy(update={"frames": reordered}))
    after, fresh = _answers(service), _answers(service, use_cache=False)
    assert [boxes for _, boxes in after] == [boxes for _, boxes in fresh]
    assert [cached for cached, _ in after] == [False, True, False]  # the middle frame is the same file
    assert [boxes for _, boxes in after] != [boxes for _, boxes in before]


def test_frames_rewritten_in_place_are_recomputed(tmp_path: Path) -> None:
    build_mini_scene(tmp_path)
    service = _service(tmp_path)
    _answers(service)
    folder = tmp_path / "scenes" / MINI_ID
    time.sleep(0.01)
    shutil.copyfile(folder / "00002.jpg", folder / "00000.jpg")
    shutil.copyfile(folder / "gt" / "instances" / "00002.png", folder / "gt" / "instances" / "00000.png")
    save_scene(tmp_path, load_scene(tmp_path, MINI_ID))
    after, fresh = _answers(service), _answers(service, use_cache=False)
    assert [a[0] for a in after] == [False, True, True] and after == [(False, fresh[0][1]), *after[1:]]
