"""Per-frame result cache on the shared volume: `cache/vision/<scene>/<backend>/<kind>/<frame>/<key>.json`.

The key hashes (backend identity, prompt, threshold, extra prompt data), so the same frame is never segmented
twice for the same question, across jobs and replicas, and answers of differently configured backends (other
weights, other oracle imperfections) never mix. Mask PNGs are written before the JSON entry and every write is
atomic (temp file + rename), so a reader that sees an entry also sees its masks; concurrent writers of one
key write identical bytes.
"""

from __future__ import annotations

import hashlib
import json
import uuid
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pydantic import Field

from tab_common.artifacts import atomic_write_bytes, to_ref
from tab_schemas.common import StrictModel
from tab_schemas.vision import Instance
from tab_vision.backends.base import FrameInput

CACHE_DIR = "cache/vision"


class CacheEntry(StrictModel):
    """One frame's answer to one question; `instances` is empty when nothing was found."""

    key: str
    has_masks: bool
    instances: list[Instance] = Field(default_factory=list)


def cache_key(**fields: Any) -> str:
    """Stable hex digest of the question (canonical JSON; floats rounded to 6 decimals)."""
    def norm(v: Any) -> Any:
        if isinstance(v, float):
            return round(v, 6)
        if isinstance(v, list | tuple):
            return [norm(x) for x in v]
        if isinstance(v, dict):
            return {k: norm(x) for k, x in v.items()}
        return v

    blob = json.dumps(norm(fields), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def frame_key(key: str, frame: FrameInput) -> str:
    """`key` for one frame's content: the colour file's path, size and mtime, and the scene's ground truth.

    The cache folder is addressed by scene id and frame index, which a re-registration reuses for other
    images; folding the content identity into the key makes an answer about the old images a miss.
    """
    path = frame.data_root / frame.record.color
    try:
        stat = path.stat()
        content: list[Any] = [frame.record.color, stat.st_size, stat.st_mtime_ns]
    except OSError:
        content = [frame.record.color, None, None]
    return cache_key(question=key, content=content, ground_truth=frame.scene.ground_truth)


def encode_mask_png(mask: np.ndarray) -> bytes:
    """uint8 0/255 single-channel PNG of a (H, W) bool mask (fast zlib level: masks compress well anyway)."""
    ok, buf = cv2.imencode(".png", mask.astype(np.uint8) * 255, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("PNG encoding of a mask failed")
    return buf.tobytes()


class ResultCache:
    """Reads and writes cache entries and their masks under one data root."""

    def __init__(self, data_root: Path) -> None:
        self.data_root = data_root

    def _dir(self, scene_id: str, backend: str, kind: str, frame: int) -> Path:
        return self.data_root / CACHE_DIR / scene_id / backend / kind / f"{frame:05d}"

    def get(self, scene_id: str, backend: str, kind: str, frame: int, key: str) -> CacheEntry | None:
        path = self._dir(scene_id, backend, kind, frame) / f"{key}.json"
        try:
            return CacheEntry.model_validate_json(path.read_bytes())
        except (FileNotFoundError, ValueError):
            return None

    def mask_path(self, scene_id: str, backend: str, kind: str, frame: int, key: str, i: int) -> Path:
        return self._dir(scene_id, backend, kind, frame) / f"{key}_{i:03d}.png"

    def write_mask(self, path: Path, mask: np.ndarray) -> str:
        """Write one mask PNG atomically and return its artifact reference."""
        atomic_write_bytes(path, encode_mask_png(mask))
        return to_ref(self.data_root, path)

    def put(self, scene_id: str, backend: str, kind: str, frame: int, entry: CacheEntry) -> None:
        path = self._dir(scene_id, backend, kind, frame) / f"{entry.key}.json"
        atomic_write_bytes(path, entry.model_dump_json().encode())

    def generation(self, scene_id: str) -> str:
        """The scene's cache generation: a random id written with its first entry (`cache/vision/<scene>/
        GENERATION`). Emptying the scene's folder starts a new one, and what replicas keep in memory about the
        scene (tab_vision.embeddings) is keyed by it, so one `rm -r` empties every layer of the scene's cache."""
        path = self.data_root / CACHE_DIR / scene_id / "GENERATION"
        try:
            return path.read_text().strip()
        except FileNotFoundError:
            atomic_write_bytes(path, uuid.uuid4().hex.encode())
            return path.read_text().strip()


__all__ = ["CACHE_DIR", "CacheEntry", "ResultCache", "cache_key", "encode_mask_png"]
