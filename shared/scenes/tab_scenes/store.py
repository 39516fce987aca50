"""Where normalised scenes live under the data root, and how services load them.

A registered scene is one JSON file, `registry/scenes/<scene_id>.json` (a `SceneModel`), written once by the
agent at registration and read by every service; the frames themselves stay wherever the scan lies.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path

from tab_schemas.errors import scene_not_found_message
from tab_schemas.scene import SceneModel

log = logging.getLogger(__name__)

REGISTRY_DIR = "registry/scenes"
LOCK_DIR = "registry/locks"


class SceneNotFound(LookupError):
    """No registered scene with this id under the data root."""

    def __init__(self, scene_id: str) -> None:
        super().__init__(scene_not_found_message(scene_id))
        self.scene_id = scene_id


class SceneRecordCorrupt(SceneNotFound):
    """The registration file exists but is not a valid `SceneModel` (written by something else): the scene is
    treated as absent (listing skips it, reads are 404) and can be removed or registered again."""

    def __init__(self, scene_id: str) -> None:
        super().__init__(scene_id)
        self.args = (f"scene record of {scene_id} is unreadable; remove and register it again",)


class SceneBusy(RuntimeError):
    """Another registration or removal of this scene id is in progress."""


@contextlib.contextmanager
def registration_lock(data_root: Path, scene_id: str) -> Iterator[None]:
    """Hold the scene id's lock (one registration or removal at a time, across processes); else `SceneBusy`.

    An advisory `flock`: released by the kernel when the holder dies, so a crash never leaves an id locked.
    """
    path = data_root / LOCK_DIR / f"{scene_id}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise SceneBusy(f"scene {scene_id} is being registered or removed right now") from exc
        yield
    finally:
        os.close(fd)


def scene_record_path(data_root: Path, scene_id: str) -> Path:
    return data_root / REGISTRY_DIR / f"{scene_id}.json"


def save_scene(data_root: Path, scene: SceneModel) -> Path:
    """Write the normalised model atomically (readers on other hosts never see half a file)."""
    path = scene_record_path(data_root, scene.scene_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(scene.model_dump_json())
    tmp.replace(path)
    _load_cached.cache_clear()
    return path


def load_scene(data_root: Path, scene_id: str) -> SceneModel:
    """The registered scene; cached per (path, mtime) so a re-registration is seen at once."""
    path = scene_record_path(data_root, scene_id)
    try:
        mtime = path.stat().st_mtime_ns
    except FileNotFoundError as exc:
        raise SceneNotFound(scene_id) from exc
    try:
        return _load_cached(str(path), mtime)
    except (ValueError, OSError) as exc:
        log.error("registry record %s is unreadable: %s", path.name, type(exc).__name__)
        raise SceneRecordCorrupt(scene_id) from exc


def delete_scene(data_root: Path, scene_id: str) -> bool:
    path = scene_record_path(data_root, scene_id)
    existed = path.exists()
    path.unlink(missing_ok=True)
    _load_cached.cache_clear()
    return existed


def list_scenes(data_root: Path) -> list[SceneModel]:
    folder = data_root / REGISTRY_DIR
    if not folder.is_dir():
        return []
    scenes = []
    for path in sorted(folder.glob("*.json")):
        try:
            scenes.append(load_scene(data_root, path.stem))
        except SceneNotFound:
            continue
    return scenes


@lru_cache(maxsize=64)
def _load_cached(path: str, mtime_ns: int) -> SceneModel:
    return SceneModel.model_validate(json.loads(Path(path).read_text()))


__all__ = [
    "REGISTRY_DIR",
    "SceneBusy",
    "SceneNotFound",
    "SceneRecordCorrupt",
    "delete_scene",
    "list_scenes",
    "load_scene",
    "registration_lock",
    "save_scene",
    "scene_record_path",
]
