"""What every backend consumes and produces, independent of web framework, cache and artifact files.

Backends see frames as `FrameInput` (so the oracle simulator can read ground truth instead of pixels) and
return `Detection`s holding boolean masks at colour resolution; the service turns them into PNG artifacts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

import numpy as np

from tab_scenes.io import read_color
from tab_schemas.scene import FrameRecord, SceneModel

if TYPE_CHECKING:  # tab_vision.embeddings reads FrameInput from here
    from tab_vision.embeddings import SceneEmbeddings

BackendKind = Literal["segment", "segment_points", "detect"]


@dataclass(frozen=True)
class FrameInput:
    """One frame of a registered scene; the colour image is decoded on first use only."""

    data_root: Path
    scene: SceneModel
    record: FrameRecord

    @cached_property
    def image(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB; raises tab_scenes.io.FrameReadError when unreadable."""
        return read_color(self.data_root, self.record)

    @property
    def size_hw(self) -> tuple[int, int]:
        """Colour resolution from the scene model, without decoding the image."""
        return self.scene.color_intrinsics.height, self.scene.color_intrinsics.width


@dataclass(frozen=True)
class PointQuery:
    """Prompts for one mask: (N, 2) pixel points with labels 1/0 and/or one xyxy box, colour pixels."""

    points: list[tuple[float, float]] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    box_xyxy: tuple[float, float, float, float] | None = None


@dataclass
class Detection:
    """One instance: score in [0, 1], xyxy box in colour pixels, optional (H, W) bool mask, optional label."""

    score: float
    box_xyxy: tuple[float, float, float, float]
    mask: np.ndarray | None = None
    label: str | None = None

    @property
    def area(self) -> int:
        return int(self.mask.sum()) if self.mask is not None else 0


@runtime_checkable
class Backend(Protocol):
    """Identity and lifecycle every backend has; `kinds` lists the endpoints it serves.

    `identity` is a stable string covering everything that changes the backend's answers (weights revision and
    output-shaping settings; not device or dtype): the result cache keys on it, so two backends share cache
    entries exactly when they would answer alike.
    """

    name: str
    kinds: tuple[BackendKind, ...]
    model_id: str
    identity: str
    device: str
    dtype: str

    def warmup(self) -> None:
        """Run one dummy forward pass so the first request does not pay for lazy initialisation."""


@runtime_checkable
class TextSegmenter(Backend, Protocol):
    def segment(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, with_masks: bool,
        embeddings: SceneEmbeddings | None = None,
    ) -> list[list[Detection]]:
        """Every instance of `prompt` per frame with score > threshold, best first, de-duplicated; image
        embeddings read from and kept in `embeddings` where given (tab_vision.embeddings)."""


@runtime_checkable
class PointSegmenter(Backend, Protocol):
    def segment_points(self, frames: Sequence[FrameInput], queries: Sequence[PointQuery],
                       embeddings: SceneEmbeddings | None = None) -> list[Detection | None]:
        """One mask per (frame, query) pair (same length lists); None when nothing is there; image embeddings
        as for `TextSegmenter.segment`."""


@runtime_checkable
class ImageEncoder(Backend, Protocol):
    def encode(self, frames: Sequence[FrameInput], embeddings: SceneEmbeddings) -> int:
        """Compute and keep in `embeddings` the image embeddings of those `frames` it does not hold yet, as the
        backend's own prompts would (same owner key); returns how many it computed."""


@runtime_checkable
class Detector(Backend, Protocol):
    def detect(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, text_threshold: float
    ) -> list[list[Detection]]:
        """Boxes (no masks) of `prompt` per frame with score > threshold, best first."""


def box_of_mask(mask: np.ndarray) -> tuple[float, float, float, float] | None:
    """Tight xyxy box (x2, y2 exclusive pixel edges) of a (H, W) bool mask; None when empty."""
    ys = np.flatnonzero(mask.any(axis=1))
    if ys.size == 0:
        return None
    xs = np.flatnonzero(mask.any(axis=0))
    return float(xs[0]), float(ys[0]), float(xs[-1] + 1), float(ys[-1] + 1)


__all__ = [
    "Backend",
    "BackendKind",
    "Detection",
    "Detector",
    "FrameInput",
    "ImageEncoder",
    "PointQuery",
    "PointSegmenter",
    "TextSegmenter",
    "box_of_mask",
]
