"""How the simulated VLM perceives an image: which registered frame it shows, and what that frame shows.

The simulator may know only what a VLM could perceive in the images of a request. So every lookup here is
about one frame, identified from the image's content (`identify_frame`), and reads only that frame's instance
map (`views`, `instance_in_box`); nothing reads the stored queries, the visibility lists of other frames, or
which object a query means. The one scene-wide fact is the vocabulary of class names (`labels`): the words a
VLM knows for the objects, not which of them is meant.

Lookups (frame numbers are `FrameRecord.index` values of the registered scene, object ids `GTObject.id`):
  scenes()                         -> registered scenes that have ground truth
  scene(scene_id)                  -> SceneModel
  labels()                         -> class names of every registered scene (the vocabulary)
  views(scene_id, frame)           -> {object id: ObjectView} of the frame (pixels, box, visible fraction, depth)
  instance_mask(scene_id, frame)   -> (H, W) int32 object id per pixel, -1 where no object
  identify_frame(image, scene_id)  -> FrameMatch: which registered frame an (RGB) image shows
  instance_in_box(scene_id, frame, box_xyxy) -> object id the box outlines, or None
"""

from __future__ import annotations

import re
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from tab_scenes.boxes import iou_xyxy
from tab_scenes.groundtruth import load_ground_truth, load_instance_mask
from tab_scenes.store import list_scenes, load_scene
from tab_scenes.views import ObjectView, frame_views
from tab_schemas.groundtruth import GroundTruth
from tab_schemas.scene import SceneModel


@dataclass(frozen=True)
class FrameMatch:
    """Best-matching registered frame for an image; `distance` is the mean absolute thumbnail difference (0..255)."""

    scene_id: str
    frame: int
    distance: float


@dataclass(frozen=True)
class FrameStats:
    """Per-object pixel counts and bounding boxes (x1, y1, x2, y2, colour pixels) of one frame's instance mask."""

    pixels: dict[int, int]
    boxes: dict[int, tuple[int, int, int, int]]


def normalise_text(text: str) -> str:
    """Lower-case words separated by single spaces."""
    return re.sub(r"[^a-z0-9]+", " ", text.lower()).strip()


def _thumbnail(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w, 3) float32 thumbnail; area resampling makes it insensitive to resize, JPEG and thin drawn boxes."""
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA).astype(np.float32)


class SimKnowledge:
    """Ground truth of every registered scene under `data_root` that has a `ground_truth` folder.

    Files are read through `tab_scenes.groundtruth` (the one reader); results are cached per scene and frame.
    """

    def __init__(self, data_root: Path, *, thumb_size: tuple[int, int] = (32, 24)) -> None:
        self.data_root = data_root
        self.thumb_size = thumb_size
        self._lock = threading.Lock()
        self._thumbs: dict[str, np.ndarray] = {}
        self._masks = lru_cache(maxsize=256)(self._load_mask)
        self._stats = lru_cache(maxsize=1024)(self._frame_stats)
        self._gt = lru_cache(maxsize=64)(self._read_ground_truth)
        self._views = lru_cache(maxsize=1024)(self._frame_views)

    def scenes(self) -> list[SceneModel]:
        return [s for s in list_scenes(self.data_root) if s.ground_truth]

    def scene(self, scene_id: str) -> SceneModel:
        return load_scene(self.data_root, scene_id)

    def ground_truth(self, scene_id: str) -> GroundTruth:
        """Objects of a scene: read only to perceive a frame that shows them (`views`) and for `labels`."""
        return self._gt(scene_id)

    def labels(self) -> list[str]:
        """The vocabulary: class names of every registered scene's objects, sorted."""
        return sorted({o.label for s in self.scenes() for o in self.ground_truth(s.scene_id).objects})

    def views(self, scene_id: str, frame: int) -> dict[int, ObjectView]:
        return self._views(scene_id, frame)

    def instance_mask(self, scene_id: str, frame: int) -> np.ndarray:
        return self._masks(scene_id, frame)

    def identify_frame(self, image: np.ndarray, scene_id: str | None = None) -> FrameMatch | None:
        """Nearest registered frame by thumbnail; `image` is (H, W, 3) uint8 RGB at any resolution."""
        thumb = _thumbnail(image, self.thumb_size)
        best: FrameMatch | None = None
        for sid in [scene_id] if scene_id else [s.scene_id for s in self.scenes()]:
            thumbs = self._scene_thumbs(sid)
            if not len(thumbs):
                continue
            dist = np.abs(thumbs - thumb).mean(axis=(1, 2, 3))
            i = int(np.argmin(dist))
            if best is None or dist[i] < best.distance:
                best = FrameMatch(sid, self.scene(sid).frames[i].index, float(dist[i]))
        return best

    def instance_in_box(self, scene_id: str, frame: int, box_xyxy: list[float], *, min_iou: float = 0.3) -> int | None:
        """The object whose mask bounding box best overlaps `box_xyxy` (colour pixels), if IoU >= `min_iou`."""
        stats = self._stats(scene_id, frame)
        scored = [(iou_xyxy(box_xyxy, b), stats.pixels[oid], oid) for oid, b in stats.boxes.items()]
        best = max(scored, default=None)
        return best[2] if best is not None and best[0] >= min_iou else None

    def _read_ground_truth(self, scene_id: str) -> GroundTruth:
        return load_ground_truth(self.data_root, self.scene(scene_id))

    def _load_mask(self, scene_id: str, frame: int) -> np.ndarray:
        return load_instance_mask(self.data_root, self.scene(scene_id), frame).astype(np.int32) - 1

    def _frame_views(self, scene_id: str, frame: int) -> dict[int, ObjectView]:
        scene = self.scene(scene_id)
        labels = (self.instance_mask(scene_id, frame) + 1).astype(np.uint16)
        return frame_views(scene, scene.frames[frame], self.ground_truth(scene_id), labels)

    def _frame_stats(self, scene_id: str, frame: int) -> FrameStats:
        labels = self.instance_mask(scene_id, frame) + 1
        counts = np.bincount(labels.ravel())
        pixels: dict[int, int] = {}
        boxes: dict[int, tuple[int, int, int, int]] = {}
        for label, sl in enumerate(ndimage.find_objects(labels), start=1):
            if sl is not None and counts[label]:
                pixels[label - 1] = int(counts[label])
                boxes[label - 1] = (sl[1].start, sl[0].start, sl[1].stop, sl[0].stop)
        return FrameStats(pixels, boxes)

    def _scene_thumbs(self, scene_id: str) -> np.ndarray:
        with self._lock:
            if scene_id not in self._thumbs:
                scene = self.scene(scene_id)
                thumbs = []
                for frame in scene.frames:
                    img = cv2.imread(str(self.data_root / frame.color), cv2.IMREAD_REDUCED_COLOR_4)
                    thumbs.append(_thumbnail(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), self.thumb_size))
                self._thumbs[scene_id] = np.stack(thumbs) if thumbs else np.zeros((0,))
            return self._thumbs[scene_id]


__all__ = ["FrameMatch", "FrameStats", "SimKnowledge", "normalise_text"]
