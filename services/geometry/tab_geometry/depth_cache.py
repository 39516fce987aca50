"""A bounded, thread-safe LRU of decoded depth frames (metres), so visibility over hundreds of frames is fast.

The LRU is cachetools'; cachetools' caches are not thread-safe, so every access holds the lock (the decode
itself runs outside it: two threads missing the same frame both decode it, which is harmless)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
from cachetools import LRUCache

from tab_scenes.io import read_depth_m
from tab_schemas.scene import FrameRecord, SceneModel


class DepthCache:
    """Decoded depth per (scene, depth file, scale); at most `max_frames` frames (640x480 float32: 1.2 MB each)."""

    def __init__(self, max_frames: int) -> None:
        self.max_frames = max_frames
        self._items: LRUCache[tuple[str, str, float], np.ndarray] | None = (
            LRUCache(max_frames) if max_frames > 0 else None
        )
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, data_root: Path, scene: SceneModel, frame: FrameRecord) -> np.ndarray:
        """(H, W) float32 read-only depth in metres, 0 = no reading; decoded once, then served from memory."""
        key = (scene.scene_id, frame.depth, scene.depth_scale)
        with self._lock:
            depth = self._items.get(key) if self._items is not None else None
            if depth is not None:
                self.hits += 1
                return depth
        depth = read_depth_m(data_root, scene, frame)
        depth.setflags(write=False)
        with self._lock:
            self.misses += 1
            if self._items is not None:
                self._items[key] = depth
        return depth

    def __len__(self) -> int:
        return len(self._items) if self._items is not None else 0

    def clear(self) -> None:
        with self._lock:
            if self._items is not None:
                self._items.clear()


__all__ = ["DepthCache"]
