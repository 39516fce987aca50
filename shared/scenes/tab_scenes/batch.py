"""Registering many scans at once: every scan in a folder, or a list of them, one result per scan.

A scan that cannot be read never stops the others: its result carries the reader's error code. Scans are read
one after another (each already validates its frames on a thread pool).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from tab_scenes.errors import SceneReadError
from tab_scenes.layouts import CONTAINER_SUFFIXES
from tab_scenes.paths import ref_of, resolve_inside
from tab_scenes.readers import read_scene
from tab_scenes.store import save_scene
from tab_schemas.scene import SceneRegisterRequest


class BatchResult(BaseModel):
    """One line of a batch registration."""

    path: str
    scene_id: str | None = None
    ok: bool
    layout: str | None = None
    num_frames: int | None = None
    num_valid_frames: int | None = None
    code: str | None = None
    message: str | None = None


def scans_in(data_root: Path, folder: str) -> list[str]:
    """References of the scans directly inside `folder`: sub-folders and `.sens`/`.r3d` files, sorted."""
    path = resolve_inside(data_root, folder)
    if not path.is_dir():
        raise SceneReadError("scene_folder_not_found", f"folder not found: {folder}", {"ref": folder})
    return [ref_of(data_root, p) for p in sorted(path.iterdir())
            if not p.name.startswith(".") and (p.is_dir() or p.suffix.lower() in CONTAINER_SUFFIXES)]


ScanItem = SceneRegisterRequest | dict[str, Any] | str


def read_list(text: str) -> list[ScanItem]:
    """A list file: a JSON list of `SceneRegisterRequest` objects (or of paths), else one path per line.

    Objects are validated per scan by `register_many`, so one bad entry is one failed line, not a failed batch.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        return [line.strip() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not isinstance(doc, list):
        raise ValueError("a JSON scan list must be a list of paths or registration objects")
    if not all(isinstance(item, str | dict) for item in doc):
        raise ValueError("a JSON scan list holds paths and registration objects only")
    return doc


def _request(item: ScanItem, max_frames: int | None) -> SceneRegisterRequest:
    if isinstance(item, SceneRegisterRequest):
        return item
    if isinstance(item, dict):
        return SceneRegisterRequest.model_validate(item)
    return SceneRegisterRequest(path=item, max_frames=max_frames)


def _path_of(item: ScanItem) -> str:
    if isinstance(item, SceneRegisterRequest):
        return item.path
    return str(item.get("path")) if isinstance(item, dict) else item


def register_many(data_root: Path, items: Iterable[ScanItem], *,
                  max_frames: int | None = None) -> Iterator[BatchResult]:
    """Read, validate and register each scan in turn; yields one `BatchResult` per item, failures included."""
    for item in items:
        path = _path_of(item)
        try:
            req = _request(item, max_frames)
            scene = read_scene(data_root, req.path, layout=req.layout, scene_id=req.scene_id, metadata=req.metadata,
                               max_frames=req.max_frames, ground_truth=req.ground_truth, proposals=req.proposals)
        except SceneReadError as exc:
            yield BatchResult(path=path, ok=False, code=exc.code, message=exc.message)
            continue
        except ValidationError as exc:
            yield BatchResult(path=path, ok=False, code="request_invalid", message=exc.errors()[0]["msg"])
            continue
        save_scene(data_root, scene)
        yield BatchResult(path=path, scene_id=scene.scene_id, ok=True, layout=scene.layout,
                          num_frames=len(scene.frames), num_valid_frames=len(scene.valid_frames))


__all__ = ["BatchResult", "ScanItem", "read_list", "register_many", "scans_in"]
