"""Reading a scene's ground truth (the one implementation; the oracle simulators and the evaluation use it).

Frame arguments are positions in the *registered* scene (`FrameRecord.index`); files on disk are named by
the source frame (`FrameRecord.name`), so subsampled registrations still find their masks.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
from pydantic import ValidationError

from tab_scenes.errors import SceneReadError
from tab_scenes.paths import resolve_inside
from tab_schemas.groundtruth import GroundTruth, ReferringQuery
from tab_schemas.scene import FrameRecord, SceneModel


def _gt_dir(data_root: Path, scene: SceneModel) -> Path:
    if scene.ground_truth is None:
        raise SceneReadError("ground_truth_missing", f"scene {scene.scene_id} has no ground truth",
                             {"scene_id": scene.scene_id})
    return resolve_inside(data_root, scene.ground_truth)


@lru_cache(maxsize=32)
def _read_json(path: str, mtime_ns: int) -> object:
    return json.loads(Path(path).read_text())


def _json(path: Path) -> object:
    try:
        return _read_json(str(path), path.stat().st_mtime_ns)
    except FileNotFoundError as exc:
        raise SceneReadError("ground_truth_missing", f"ground-truth file missing: {path.name}") from exc
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneReadError("ground_truth_invalid", f"cannot read {path.name}: {exc}") from exc


def load_ground_truth(data_root: Path, scene: SceneModel) -> GroundTruth:
    """objects.json: every object's id, class, attributes and axis-aligned box (aligned frame)."""
    try:
        return GroundTruth.model_validate(_json(_gt_dir(data_root, scene) / "objects.json"))
    except ValidationError as exc:
        raise SceneReadError("ground_truth_invalid", f"objects.json: {exc.errors()[0]['msg']}") from exc


def load_queries(data_root: Path, scene: SceneModel) -> list[ReferringQuery]:
    """queries.json: referring expressions with their target ids; [] when the scene ships none."""
    path = _gt_dir(data_root, scene) / "queries.json"
    if not path.is_file():
        return []
    raw = _json(path)
    try:
        return [ReferringQuery.model_validate(q) for q in raw] if isinstance(raw, list) else []
    except ValidationError as exc:
        raise SceneReadError("ground_truth_invalid", f"queries.json: {exc.errors()[0]['msg']}") from exc


def _frame(scene: SceneModel, frame: FrameRecord | int) -> FrameRecord:
    if isinstance(frame, FrameRecord):
        return frame
    if not 0 <= frame < len(scene.frames):
        raise SceneReadError("frame_not_found", f"scene {scene.scene_id} has no frame {frame}", {"frame": frame})
    return scene.frames[frame]


def load_instance_mask(data_root: Path, scene: SceneModel, frame: FrameRecord | int) -> np.ndarray:
    """(H, W) uint16 instance image at colour resolution: object id + 1, 0 = no object."""
    rec = _frame(scene, frame)
    path = _gt_dir(data_root, scene) / "instances" / f"{rec.name}.png"
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SceneReadError("ground_truth_missing", f"no instance mask for frame {rec.name}", {"frame": rec.index})
    if img.dtype != np.uint16 or img.ndim != 2:
        raise SceneReadError("ground_truth_invalid", f"instance mask {rec.name} must be single-channel uint16")
    return img


def load_visible(data_root: Path, scene: SceneModel) -> dict[int, list[int]]:
    """{registered frame index: ids of objects with at least the generator's minimum pixels in that frame}."""
    raw = _json(_gt_dir(data_root, scene) / "visible.json")
    if not isinstance(raw, dict):
        raise SceneReadError("ground_truth_invalid", "visible.json must map frame numbers to id lists")
    by_source = {int(k): list(v) for k, v in raw.items()}
    return {f.index: by_source.get(int(f.name), []) for f in scene.frames if f.name.isdigit()}


__all__ = ["load_ground_truth", "load_instance_mask", "load_queries", "load_visible"]
