"""Per-frame image embeddings kept in memory, so that a frame is put through a model's vision encoder once.

Why: in SAM3 the vision encoder (a 32-layer ViT-L at 1008 px) is ~93% of a frame's compute and depends on the
image only; the text-prompted detector and the point-prompted tracker heads that follow it are cheap. A query
segments the same frames several times (coarse filter, STE tracking, MGE point prompts), and a second query on
the same scan segments them again, with another prompt. transformers exposes the split
(`Sam3Model.get_vision_features` then `forward(vision_embeds=...)`, `get_image_embeddings` for the point models).

The cache is one replica's memory, bounded in bytes, least recently used out first. Entries are addressed by
(model identity, scene, the scene's cache generation, the frame's content identity), so:
* another model, or another image under a re-registered frame index, is a miss (the result cache's rule);
* emptying the scene's result cache (`cache/vision/<scene>/`, what a benchmark's cold query does) starts a new
  generation, and every replica's embeddings of that scene become misses;
* a request with `use_cache: false` neither reads nor writes it (the authors' schedule recomputes everything).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any

from tab_vision.backends.base import FrameInput
from tab_vision.cache import frame_key


class EmbeddingCache:
    """Values with a size in bytes, at most `capacity_bytes` in all; the least recently used go first."""

    def __init__(self, capacity_bytes: int) -> None:
        self.capacity_bytes = capacity_bytes
        self._entries: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._used = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable) -> Any | None:
        with self._lock:
            entry = self._entries.get(key)
            if entry is None:
                self.misses += 1
                return None
            self._entries.move_to_end(key)
            self.hits += 1
            return entry[0]

    def put(self, key: Hashable, value: Any, nbytes: int) -> None:
        """Keep `value` unless it alone exceeds the capacity; evict the least recently used beyond it."""
        if nbytes > self.capacity_bytes:
            return
        with self._lock:
            old = self._entries.pop(key, None)
            if old is not None:
                self._used -= old[1]
            self._entries[key] = (value, nbytes)
            self._used += nbytes
            while self._used > self.capacity_bytes:
                _, (_, size) = self._entries.popitem(last=False)
                self._used -= size

    @property
    def used_bytes(self) -> int:
        return self._used

    def __len__(self) -> int:
        return len(self._entries)


@dataclass(frozen=True)
class SceneEmbeddings:
    """One request's view of the cache: the frames of one scene in its current cache generation."""

    cache: EmbeddingCache
    scene_id: str
    generation: str

    def _key(self, owner: str, frame: FrameInput) -> tuple[str, ...]:
        return owner, self.scene_id, self.generation, str(frame.record.index), frame_key(owner, frame)

    def get(self, owner: str, frame: FrameInput) -> Any | None:
        """`owner`'s embedding of `frame` (owner: a model identity and which of its encoders), or None."""
        return self.cache.get(self._key(owner, frame))

    def put(self, owner: str, frame: FrameInput, value: Any, nbytes: int) -> None:
        self.cache.put(self._key(owner, frame), value, nbytes)

    def missing(self, owner: str, frames: Sequence[FrameInput]) -> list[FrameInput]:
        """The distinct frames of `frames` (first occurrence, in order) whose embedding `owner` does not hold:
        what an encode-ahead has to compute."""
        return [f for f in {f.record.index: f for f in frames}.values() if self.get(owner, f) is None]


__all__ = ["EmbeddingCache", "SceneEmbeddings"]
