"""SIMULATOR backend (not a model): answers segmentation, points and detection from ground-truth instance masks.

It reads a scene's `gt/` folder (objects.json, instances/NNNNN.png with pixel = object id + 1) and degrades the
truth in configurable, seeded ways (erosion/dilation, spill into touching instances, missed instances, false
positives, score jitter), deterministic per (scene, frame, prompt). A latency model lets benchmarks stand in
for a GPU: `batch_cost_s + frame_cost_s * frames` per call.
"""

from __future__ import annotations

import hashlib
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from tab_schemas.groundtruth import GroundTruth
from tab_vision.backends.base import BackendKind, Detection, FrameInput, PointQuery, box_of_mask


class GroundTruthMissing(LookupError):
    """The scene has no ground-truth instance masks, so the oracle cannot answer for it."""


@dataclass(frozen=True)
class OracleConfig:
    """Imperfections and latency of the simulator; all zero gives the exact ground truth."""

    seed: int = 0
    mask_px: int = 0
    spill_px: int = 0
    miss_rate: float = 0.0
    false_positive_rate: float = 0.0
    score: float = 0.9
    false_positive_score: float = 0.6
    score_jitter: float = 0.0
    min_pixels: int = 1
    batch_cost_s: float = 0.0
    frame_cost_s: float = 0.0


def _singular(word: str) -> str:
    """English singular of a class word, enough for furniture names (boxes, shelves, lamps, benches)."""
    for suffix, repl in (("ies", "y"), ("ves", "f"), ("ches", "ch"), ("shes", "sh"), ("xes", "x"), ("ses", "s")):
        if word.endswith(suffix) and len(word) > len(suffix) + 1:
            return word[: -len(suffix)] + repl
    if word.endswith("s") and not word.endswith(("ss", "us")) and len(word) > 2:
        return word[:-1]
    return word


def _words(text: str) -> list[str]:
    return [_singular(w) for w in re.findall(r"[a-z0-9]+", text.lower().replace("_", " "))]


def match_class(prompt: str, classes: Sequence[str]) -> str | None:
    """The class a prompt names: case- and plural-insensitive, attributes ignored, longest class name wins.

    "red chairs" -> "chair"; "trash can" beats "can"; "armchair" does not match "chair".
    """
    words = _words(prompt)
    best: tuple[int, str] | None = None
    for cls in dict.fromkeys(classes):
        cw = _words(cls)
        n = len(cw)
        if n and any(words[i : i + n] == cw for i in range(len(words) - n + 1)) and (best is None or n > best[0]):
            best = (n, cls)
    return best[1] if best else None


def _rng(*parts: object) -> np.random.Generator:
    digest = hashlib.sha256("|".join(map(str, parts)).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


@lru_cache(maxsize=32)
def _load_gt(path: str, mtime_ns: int) -> GroundTruth:
    return GroundTruth.model_validate_json(Path(path).read_text())


@lru_cache(maxsize=256)
def _load_instances(path: str, mtime_ns: int) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2:
        raise GroundTruthMissing(f"unreadable instance mask {path}")
    return img


class OracleBackend:
    """Ground-truth answers for every endpoint kind (a simulator for tests and benchmarks)."""

    name = "oracle"
    kinds: tuple[BackendKind, ...] = ("segment", "segment_points", "detect")
    model_id = "oracle-simulator"
    device = "cpu"
    dtype = "none"

    def __init__(self, config: OracleConfig | None = None) -> None:
        self.config = config or OracleConfig()

    def warmup(self) -> None:
        """Nothing to initialise."""

    def _gt_dir(self, frame: FrameInput) -> Path:
        if frame.scene.ground_truth is None:
            raise GroundTruthMissing(f"scene {frame.scene.scene_id} has no ground truth")
        return frame.data_root / frame.scene.ground_truth

    def ground_truth(self, frame: FrameInput) -> GroundTruth:
        path = self._gt_dir(frame) / "objects.json"
        if not path.is_file():
            raise GroundTruthMissing(f"scene {frame.scene.scene_id} has no objects.json")
        return _load_gt(str(path), path.stat().st_mtime_ns)

    def instance_map(self, frame: FrameInput) -> np.ndarray:
        """(H, W) uint16 map of object id + 1 (0 = none) at colour resolution."""
        path = self._gt_dir(frame) / "instances" / f"{frame.record.name}.png"
        if not path.is_file():
            raise GroundTruthMissing(f"no instance mask for frame {frame.record.index} of {frame.scene.scene_id}")
        return _load_instances(str(path), path.stat().st_mtime_ns)

    def _pay_latency(self, n_frames: int) -> None:
        cost = self.config.batch_cost_s + self.config.frame_cost_s * n_frames
        if cost > 0:
            time.sleep(cost)

    def _degrade(self, inst: np.ndarray, object_id: int) -> np.ndarray:
        """The object's mask after erosion/dilation and spill into the instances it touches."""
        mask = inst == object_id + 1
        c = self.config
        if c.mask_px:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(c.mask_px) + 1,) * 2)
            op = cv2.dilate if c.mask_px > 0 else cv2.erode
            mask = op(mask.astype(np.uint8), kernel).astype(bool)
        if c.spill_px:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * c.spill_px + 1,) * 2)
            grown = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
            mask |= grown & (inst > 0) & (inst != object_id + 1)
        return mask

    def _score(self, base: float, rng: np.random.Generator) -> float:
        jitter = rng.uniform(-self.config.score_jitter, self.config.score_jitter) if self.config.score_jitter else 0.0
        return float(np.clip(base + jitter, 0.0, 1.0))

    def _instances(self, frame: FrameInput, prompt: str, threshold: float, with_masks: bool) -> list[Detection]:
        gt = self.ground_truth(frame)
        cls = match_class(prompt, [o.label for o in gt.objects])
        inst = self.instance_map(frame)
        ids, counts = np.unique(inst, return_counts=True)
        visible = {int(i) - 1 for i, n in zip(ids, counts, strict=True) if i > 0 and n >= self.config.min_pixels}
        key = (self.config.seed, frame.scene.scene_id, frame.record.index, " ".join(_words(prompt)))
        rng = _rng(*key)
        dets: list[Detection] = []
        for obj in gt.objects:
            if obj.id not in visible:
                continue
            draw = rng.random()
            if obj.label != cls or draw < self.config.miss_rate:
                continue
            dets.append(self._detection(inst, obj.id, self._score(self.config.score, rng), cls, with_masks))
        others = sorted(o.id for o in gt.objects if o.id in visible and o.label != cls and not o.structural)
        if others and rng.random() < self.config.false_positive_rate:
            wrong = others[int(rng.integers(len(others)))]
            dets.append(self._detection(inst, wrong, self._score(self.config.false_positive_score, rng), cls,
                                        with_masks))
        dets = [d for d in dets if d.score > threshold and d.box_xyxy[2] > d.box_xyxy[0]]
        return sorted(dets, key=lambda d: -d.score)

    def _detection(self, inst: np.ndarray, object_id: int, score: float, label: str | None,
                   with_masks: bool) -> Detection:
        mask = self._degrade(inst, object_id)
        box = box_of_mask(mask) or (0.0, 0.0, 0.0, 0.0)
        return Detection(score=score, box_xyxy=box, mask=mask if with_masks else None, label=label)

    def segment(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, with_masks: bool
    ) -> list[list[Detection]]:
        self._pay_latency(len(frames))
        return [self._instances(f, prompt, threshold, with_masks) for f in frames]

    def detect(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, text_threshold: float
    ) -> list[list[Detection]]:
        self._pay_latency(len(frames))
        return [self._instances(f, prompt, threshold, with_masks=False) for f in frames]

    def segment_points(self, frames: Sequence[FrameInput], queries: Sequence[PointQuery]) -> list[Detection | None]:
        """The instance under the first positive point inside the image, else the one filling most of the box."""
        self._pay_latency(len(frames))
        return [self._under(f, q) for f, q in zip(frames, queries, strict=True)]

    def _under(self, frame: FrameInput, query: PointQuery) -> Detection | None:
        inst = self.instance_map(frame)
        h, w = inst.shape
        object_id = -1
        for (u, v), label in zip(query.points, query.labels, strict=True):
            x, y = round(u), round(v)
            if label == 1 and 0 <= x < w and 0 <= y < h:
                object_id = int(inst[y, x]) - 1
                break
        if object_id < 0 and query.box_xyxy is not None:
            x1, y1, x2, y2 = (round(c) for c in query.box_xyxy)
            crop = inst[max(y1, 0) : max(y2, 0), max(x1, 0) : max(x2, 0)]
            ids, counts = np.unique(crop[crop > 0], return_counts=True)
            object_id = int(ids[np.argmax(counts)]) - 1 if ids.size else -1
        if object_id < 0:
            return None
        rng = _rng(self.config.seed, frame.scene.scene_id, frame.record.index, "point", object_id)
        if rng.random() < self.config.miss_rate:
            return None
        return self._detection(inst, object_id, self._score(self.config.score, rng), None, with_masks=True)


__all__ = ["GroundTruthMissing", "OracleBackend", "OracleConfig", "match_class"]
