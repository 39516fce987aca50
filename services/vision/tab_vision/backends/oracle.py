"""SIMULATOR backend (not a model): answers segmentation, points and detection from ground-truth instance masks.

It reads a scene's ground truth through `tab_scenes.groundtruth` (objects and uint16 instance masks, pixel =
object id + 1) and perceives each frame through `tab_scenes.views.frame_views` (pixels and visible fraction of
every object in *that* frame only). Two profiles:

- `realistic` (the default everywhere but unit tests that isolate another part) errs like a segmentation model,
  with content-dependent, seeded errors; the curves are `RealisticErrors` below (docs/simulators.md).
- `perfect` returns the exact ground truth, for tests that need it.

The uniform knobs (erosion/dilation, spill, miss rate, false positives, score jitter) add on top of either
profile. Everything is deterministic per (seed, scene, frame, prompt, object). `identity` hashes every setting,
so the result cache never serves one configuration's answers to another. A latency model lets benchmarks
stand in for a GPU: `batch_cost_s + frame_cost_s * frames` per call, one call at a time per backend (a GPU runs
one batch at a time, so concurrent requests queue; tab_sim.latency), the simulator's own work hidden inside it.
A frame whose ViT trunk output the request may reuse (tab_vision.embeddings: the same cache, capacity and keys as
the model backends, holding a marker of the trunk output's size; text and point prompts share it, as SAM3's
detector and tracker do) costs `head_frame_cost_s` instead.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
import time
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from tab_scenes.groundtruth import load_ground_truth, load_instance_mask
from tab_scenes.views import ObjectView, frame_views
from tab_scenes.vocabulary import match_class, words
from tab_schemas.groundtruth import GroundTruth
from tab_vision.backends.base import BackendKind, Detection, FrameInput, PointQuery, box_of_mask
from tab_vision.embeddings import SceneEmbeddings

# Fields of OracleConfig that only delay answers; every other field changes them and so enters the identity.
_LATENCY_FIELDS = frozenset({"batch_cost_s", "frame_cost_s", "head_frame_cost_s"})
#: Bytes of one frame's kept SAM3 embedding, which the simulator's cache entries stand for: the ViT trunk's
#: output (72 x 72 patches x 1024 channels in bf16) that the detector and the tracker share (tab_vision.embeddings).
SAM3_EMBEDDING_BYTES = 72 * 72 * 1024 * 2
#: The one encoder whose output the detector (text prompts) and the tracker (points) share, as in SAM3.
SAM3_TRUNK = "sam3-vit"
_MASK_CACHE_SIZE = 256
_VIEW_CACHE_SIZE = 8192


OracleProfile = Literal["realistic", "perfect"]

#: Classes a text-prompted segmenter confuses (each way): prompting "chair" also finds armchairs and stools.
CONFUSABLE: dict[str, tuple[str, ...]] = {
    "chair": ("armchair", "stool", "ottoman"),
    "armchair": ("chair", "sofa"),
    "sofa": ("armchair",),
    "table": ("desk", "coffee table", "nightstand"),
    "desk": ("table",),
    "coffee table": ("table", "ottoman"),
    "cabinet": ("dresser", "nightstand", "bookshelf"),
    "dresser": ("cabinet",),
    "nightstand": ("cabinet", "table"),
    "bookshelf": ("cabinet",),
    "monitor": ("tv", "laptop"),
    "tv": ("monitor",),
    "laptop": ("monitor",),
    "ottoman": ("box", "chair"),
    "box": ("ottoman", "trash can"),
    "trash can": ("box",),
    "pillow": (),
    "bed": ("sofa",),
    "lamp": ("plant",),
    "plant": ("lamp",),
}


@dataclass(frozen=True)
class RealisticErrors:
    """The `realistic` profile's error curves, fixed before the method is measured (docs/simulators.md).

    With p = visible pixels (colour image, 1296x968 for the synthetic scans) and f = visible fraction
    (`tab_scenes.views`):
      P(miss)      = miss_floor + miss_small * exp(-p / small_px) + miss_occluded * (1 - f)^2   (at most 0.95)
      score        = score_base + score_fraction * f - score_small * exp(-p / small_px) + N(0, score_noise)
      P(confusion) = confusion_rate for each visible instance of a class in `CONFUSABLE[prompted class]`,
                     scored confusion_score + score_fraction/2 * f + noise (often below a 0.5 threshold)
      P(spill)     = spill_rate per returned mask: it grows by spill_min_px..spill_max_px pixels into the instances
                     it touches
      boundary     = each mask eroded or dilated by up to boundary_px pixels (uniform)
      P(false pos) = false_positive_rate per frame and prompt: one visible instance of another class
    """

    miss_floor: float = 0.03
    miss_small: float = 0.6
    miss_occluded: float = 0.45
    small_px: float = 2500.0
    score_base: float = 0.55
    score_fraction: float = 0.4
    score_small: float = 0.25
    score_noise: float = 0.05
    confusion_rate: float = 0.15
    confusion_score: float = 0.3
    spill_rate: float = 0.3
    spill_min_px: int = 3
    spill_max_px: int = 8
    boundary_px: int = 1
    false_positive_rate: float = 0.05

    def p_miss(self, view: ObjectView) -> float:
        p = self.miss_floor + self.miss_small * np.exp(-view.pixels / self.small_px)
        return float(min(0.95, p + self.miss_occluded * (1.0 - view.fraction) ** 2))

    def score(self, view: ObjectView, rng: np.random.Generator, base: float | None = None) -> float:
        start = self.score_base if base is None else base
        s = start + self.score_fraction * view.fraction - self.score_small * np.exp(-view.pixels / self.small_px)
        return float(np.clip(s + rng.normal(0.0, self.score_noise), 0.01, 0.99))


REALISTIC = RealisticErrors()


@dataclass(frozen=True)
class OracleConfig:
    """Profile, extra uniform imperfections and latency of the simulator; `perfect` with all zero is the truth."""

    profile: OracleProfile = "realistic"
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
    head_frame_cost_s: float | None = None  # None: a reused embedding saves nothing


def _rng(*parts: object) -> np.random.Generator:
    digest = hashlib.sha256("|".join(map(str, parts)).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def oracle_identity(config: OracleConfig) -> str:
    """`oracle-simulator@<hash>` of every setting that changes an answer (latency settings excluded)."""
    settings: dict[str, object] = {k: v for k, v in dataclasses.asdict(config).items() if k not in _LATENCY_FIELDS}
    if config.profile == "realistic":
        settings["curves"] = dataclasses.asdict(REALISTIC)
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]
    return f"oracle-simulator@{digest}"


class OracleBackend:
    """Ground-truth answers for every endpoint kind (a simulator for tests and benchmarks)."""

    name = "oracle"
    kinds: tuple[BackendKind, ...] = ("segment", "segment_points", "detect")
    model_id = "oracle-simulator"
    device = "cpu"
    dtype = "none"

    def __init__(self, config: OracleConfig | None = None) -> None:
        self.config = config or OracleConfig()
        self.identity = oracle_identity(self.config)
        self._masks: OrderedDict[tuple[str, str, str], np.ndarray] = OrderedDict()
        self._views: OrderedDict[tuple[str, str, str], dict[int, ObjectView]] = OrderedDict()
        self._masks_lock = threading.Lock()
        self._gpu = threading.Lock()

    def warmup(self) -> None:
        """Nothing to initialise."""

    def ground_truth(self, frame: FrameInput) -> GroundTruth:
        """The scene's objects; raises tab_scenes SceneReadError (ground_truth_missing/_invalid)."""
        return load_ground_truth(frame.data_root, frame.scene)

    def instance_map(self, frame: FrameInput) -> np.ndarray:
        """(H, W) uint16 map of object id + 1 (0 = none) at colour resolution, decoded once per process.

        Ground truth of a registered folder is treated as immutable, as the on-disk result cache treats it.
        """
        key = self._key(frame)
        with self._masks_lock:
            hit = self._masks.get(key)
            if hit is not None:
                self._masks.move_to_end(key)
                return hit
        inst = load_instance_mask(frame.data_root, frame.scene, frame.record)
        inst.setflags(write=False)
        with self._masks_lock:
            self._masks[key] = inst
            while len(self._masks) > _MASK_CACHE_SIZE:
                self._masks.popitem(last=False)
        return inst

    def views(self, frame: FrameInput) -> dict[int, ObjectView]:
        """What this frame shows of each object (pixels, box, visible fraction), computed once per process."""
        key = self._key(frame)
        with self._masks_lock:
            hit = self._views.get(key)
            if hit is not None:
                self._views.move_to_end(key)
                return hit
        views = frame_views(frame.scene, frame.record, self.ground_truth(frame), self.instance_map(frame),
                            min_pixels=self.config.min_pixels)
        with self._masks_lock:
            self._views[key] = views
            while len(self._views) > _VIEW_CACHE_SIZE:
                self._views.popitem(last=False)
        return views

    @staticmethod
    def _key(frame: FrameInput) -> tuple[str, str, str]:
        return (str(frame.data_root), frame.scene.ground_truth or "", frame.record.name)

    @property
    def realistic(self) -> bool:
        return self.config.profile == "realistic"

    def _owner(self, encoder: str) -> str:
        """The key of this backend's kept embeddings of `encoder` (tab_vision.embeddings)."""
        return f"{self.identity}|{encoder}"

    def batch_cost(self, frames: Sequence[FrameInput], embeddings: SceneEmbeddings | None = None,
                   encoder: str = "") -> float:
        """Modeled seconds of one batch: `batch_cost_s` plus, per distinct frame, `frame_cost_s`, or
        `head_frame_cost_s` where `embeddings` holds the frame's embedding for `encoder` (else it is kept now)."""
        c = self.config
        unique = list({f.record.index: f for f in frames}.values())
        head = c.frame_cost_s if c.head_frame_cost_s is None else c.head_frame_cost_s
        owner = self._owner(encoder)
        reused = 0
        if embeddings is not None:
            for f in unique:
                if embeddings.get(owner, f) is not None:
                    reused += 1
                else:
                    embeddings.put(owner, f, True, SAM3_EMBEDDING_BYTES)
        return c.batch_cost_s + c.frame_cost_s * (len(unique) - reused) + head * reused

    @contextmanager
    def _modeled_gpu(self, cost: float) -> Iterator[None]:
        """One batch of `cost` seconds on the modeled GPU, batches one at a time. The simulator's own CPU work
        runs inside that time, not after it: it stands for no cost of the model, so a benchmark measures the
        modeled GPU (or the simulator, only where it is slower)."""
        if cost <= 0:
            yield
            return
        with self._gpu:
            start = time.perf_counter()
            yield
            time.sleep(max(0.0, cost - (time.perf_counter() - start)))

    def _degrade(self, inst: np.ndarray, object_id: int, rng: np.random.Generator,
                 box: tuple[float, float, float, float] | None) -> tuple[np.ndarray, tuple[int, int]]:
        """The object's mask after boundary error, erosion/dilation and spill into the instances it touches, as a
        crop of the instance map around `box` (the object's pixels) and the crop's (x, y) offset."""
        c = self.config
        grow, spill = c.mask_px, c.spill_px
        if self.realistic:
            grow += int(rng.integers(-REALISTIC.boundary_px, REALISTIC.boundary_px + 1))
            if rng.random() < REALISTIC.spill_rate:
                spill += int(rng.integers(REALISTIC.spill_min_px, REALISTIC.spill_max_px + 1))
        h, w = inst.shape
        pad = abs(grow) + spill + 2
        x1, y1, x2, y2 = (0, 0, w, h) if box is None else (int(v) for v in box)
        x1, y1, x2, y2 = max(x1 - pad, 0), max(y1 - pad, 0), min(x2 + pad, w), min(y2 + pad, h)
        crop = inst[y1:y2, x1:x2]
        mask = crop == object_id + 1
        if grow:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(grow) + 1,) * 2)
            op = cv2.dilate if grow > 0 else cv2.erode
            shaped = op(mask.astype(np.uint8), kernel).astype(bool)
            mask = shaped if shaped.any() else mask
        if spill:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * spill + 1,) * 2)
            grown = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
            mask |= grown & (crop > 0) & (crop != object_id + 1)
        return mask, (x1, y1)

    def _score(self, view: ObjectView, rng: np.random.Generator, *, confused: bool = False) -> float:
        if self.realistic:
            base = REALISTIC.confusion_score if confused else None
            score = REALISTIC.score(view, rng, base)
        else:
            score = self.config.false_positive_score if confused else self.config.score
        jitter = rng.uniform(-self.config.score_jitter, self.config.score_jitter) if self.config.score_jitter else 0.0
        return float(np.clip(score + jitter, 0.0, 1.0))

    def _missed(self, view: ObjectView, rng: np.random.Generator) -> bool:
        p = self.config.miss_rate + (REALISTIC.p_miss(view) if self.realistic else 0.0)
        return rng.random() < min(p, 0.95)

    def _instances(self, frame: FrameInput, prompt: str, threshold: float, with_masks: bool) -> list[Detection]:
        gt = self.ground_truth(frame)
        cls = match_class(prompt, [o.label for o in gt.objects])
        views = self.views(frame)
        key = (self.config.seed, frame.scene.scene_id, frame.record.index, " ".join(words(prompt)))
        confusable = set(CONFUSABLE.get(cls or "", ())) if self.realistic else set()
        dets: list[Detection] = []
        for obj_id, view in sorted(views.items()):
            label = view.object.label
            if label != cls and label not in confusable:
                continue
            rng = _rng(*key, obj_id)
            if label != cls and rng.random() >= REALISTIC.confusion_rate:
                continue
            if self._missed(view, rng):
                continue
            dets.append(self._detection(frame, obj_id, self._score(view, rng, confused=label != cls), cls,
                                        with_masks, rng))
        rng = _rng(*key, "false-positive")
        fp_rate = self.config.false_positive_rate + (REALISTIC.false_positive_rate if self.realistic else 0.0)
        others = [v for i, v in sorted(views.items()) if v.object.label != cls and not v.object.structural]
        if others and rng.random() < fp_rate:
            wrong = others[int(rng.integers(len(others)))]
            dets.append(self._detection(frame, wrong.object.id, self._score(wrong, rng, confused=True), cls,
                                        with_masks, rng))
        dets = [d for d in dets if d.score > threshold and d.box_xyxy[2] > d.box_xyxy[0]]
        return sorted(dets, key=lambda d: -d.score)

    def _detection(self, frame: FrameInput, object_id: int, score: float, label: str | None,
                   with_masks: bool, rng: np.random.Generator) -> Detection:
        """A detection of `object_id`: its degraded mask, whose box is the detection's box even without masks."""
        inst = self.instance_map(frame)
        view = self.views(frame).get(object_id)
        crop, (x0, y0) = self._degrade(inst, object_id, rng, view.box_xyxy if view is not None else None)
        tight = box_of_mask(crop)
        box = (tight[0] + x0, tight[1] + y0, tight[2] + x0, tight[3] + y0) if tight else (0.0, 0.0, 0.0, 0.0)
        mask = None
        if with_masks:
            mask = np.zeros(inst.shape, dtype=bool)
            mask[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]] = crop
        return Detection(score=score, box_xyxy=box, mask=mask, label=label)

    def segment(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, with_masks: bool,
        embeddings: SceneEmbeddings | None = None,
    ) -> list[list[Detection]]:
        with self._modeled_gpu(self.batch_cost(frames, embeddings, SAM3_TRUNK)):
            return [self._instances(f, prompt, threshold, with_masks) for f in frames]

    def encode(self, frames: Sequence[FrameInput], embeddings: SceneEmbeddings) -> int:
        """Keep the trunk marker of every frame not yet held, at the full `frame_cost_s` per frame (the trunk is
        ~90% of a frame's cost, `tab_sim.latency.sam3_head_share`; charging all of it keeps the model
        conservative) plus `batch_cost_s`; a batch whose frames are all held costs nothing."""
        owner = self._owner(SAM3_TRUNK)
        missing = embeddings.missing(owner, frames)
        if missing:
            with self._modeled_gpu(self.config.batch_cost_s + self.config.frame_cost_s * len(missing)):
                for f in missing:
                    embeddings.put(owner, f, True, SAM3_EMBEDDING_BYTES)
        return len(missing)

    def detect(
        self, frames: Sequence[FrameInput], prompt: str, threshold: float, text_threshold: float
    ) -> list[list[Detection]]:
        with self._modeled_gpu(self.batch_cost(frames)):
            return [self._instances(f, prompt, threshold, with_masks=False) for f in frames]

    def segment_points(self, frames: Sequence[FrameInput], queries: Sequence[PointQuery],
                       embeddings: SceneEmbeddings | None = None) -> list[Detection | None]:
        """The instance under the first positive point inside the image, else the one filling most of the box;
        the same error model as text prompts (misses by size and occlusion, boundary error, spill)."""
        with self._modeled_gpu(self.batch_cost(frames, embeddings, SAM3_TRUNK)):
            return [self._under(f, q) for f, q in zip(frames, queries, strict=True)]

    def _under(self, frame: FrameInput, query: PointQuery) -> Detection | None:
        inst, views = self.instance_map(frame), self.views(frame)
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
        view = views.get(object_id)
        if object_id < 0 or view is None:
            return None
        rng = _rng(self.config.seed, frame.scene.scene_id, frame.record.index, "point", object_id)
        if self._missed(view, rng):
            return None
        return self._detection(frame, object_id, self._score(view, rng), None, with_masks=True, rng=rng)


__all__ = ["CONFUSABLE", "REALISTIC", "SAM3_EMBEDDING_BYTES", "SAM3_TRUNK", "OracleBackend", "OracleConfig",
           "OracleProfile", "RealisticErrors", "match_class", "oracle_identity"]
