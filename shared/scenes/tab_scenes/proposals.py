"""3D instance proposals of a scene (other systems' predicted boxes) and snapping a box to the best of them.

Formats (those in ../shared/data/scannet-gt/): an object list `{"scene_id", "objects": [{"id", "label",
"score"?, "min"/"max" or "center"/"size"}]}` (Transcrib3D's instance predictions, our `objects_gt_aabb.json`),
a list of `{"bbox_id", "target", "bbox_3d": [cx, cy, cz, dx, dy, dz]}` (SeeGround/SPAZER lookup tables, what
the reference evaluates Mask3D with), and ScanRefer-style `.npy` rows `cx, cy, cz, dx, dy, dz[, nyu40, id]`.

Snapping follows the reference's `proposal_matching`: among the proposals that lie inside the scene, the one of
highest IoU with the box, if that IoU exceeds 0.25; else the box stays as reconstructed.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tab_scenes.boxes import iou_3d_many
from tab_scenes.errors import SceneReadError
from tab_schemas.agent import SnappedBox
from tab_schemas.scene import SceneModel

log = logging.getLogger(__name__)

SNAP_MIN_IOU = 0.25
_MAX_FILE = 64 << 20
_MAX_PROPOSALS = 100_000


@dataclass(frozen=True)
class Proposal:
    proposal_id: int
    label: str | None
    score: float | None
    box: tuple[float, float, float, float, float, float]


def _box(entry: dict[str, Any]) -> tuple[float, float, float, float, float, float]:
    if "bbox_3d" in entry:
        box = [float(v) for v in entry["bbox_3d"]]
    elif "min" in entry and "max" in entry:
        lo, hi = np.asarray(entry["min"], float).reshape(3), np.asarray(entry["max"], float).reshape(3)
        box = [*((lo + hi) / 2).tolist(), *(hi - lo).tolist()]
    else:
        box = [*map(float, entry["center"]), *map(float, entry["size"])]
    if len(box) != 6:
        raise ValueError(f"a box needs 6 numbers (cx, cy, cz, dx, dy, dz), got {len(box)}")
    return (box[0], box[1], box[2], box[3], box[4], box[5])


def _from_json(doc: object) -> list[Proposal]:
    entries = doc.get("objects") if isinstance(doc, dict) else doc
    if not isinstance(entries, list):
        raise ValueError("expected a list of proposals or an object with 'objects'")
    out = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise ValueError(f"proposal {i} is not an object")
        pid = e.get("id", e.get("bbox_id", i))
        if pid is None:
            raise ValueError(f"proposal {i} has a null id")
        label = e.get("label", e.get("target"))
        score = e.get("score")
        out.append(Proposal(int(pid), None if label is None else str(label),
                            None if score is None else float(score), _box(e)))
    return out


def _from_npy(path: Path) -> list[Proposal]:
    arr = np.load(path, allow_pickle=False)
    if arr.ndim != 2 or arr.shape[1] < 6:
        raise ValueError(f"expected (N, >=6) rows, got {arr.shape}")
    ids = arr[:, 7].astype(int) if arr.shape[1] >= 8 else np.arange(len(arr))
    return [Proposal(int(i), None, None, _box({"bbox_3d": row[:6]})) for i, row in zip(ids, arr, strict=True)]


def load_proposals(path: Path) -> list[Proposal]:
    """Every well-formed proposal of the file; raises `SceneReadError("proposals_invalid")` otherwise."""
    try:
        if path.stat().st_size > _MAX_FILE:
            raise ValueError("file larger than 64 MiB")
        props = _from_npy(path) if path.suffix == ".npy" else _from_json(json.loads(path.read_text()))
    except FileNotFoundError as exc:
        raise SceneReadError("proposals_invalid", f"proposals file not found: {path.name}") from exc
    except (OSError, ValueError, TypeError, KeyError, UnicodeDecodeError) as exc:
        raise SceneReadError("proposals_invalid", f"cannot read proposals {path.name}: {exc}") from exc
    if len(props) > _MAX_PROPOSALS:
        raise SceneReadError("proposals_invalid", f"more than {_MAX_PROPOSALS} proposals")
    boxes = np.array([p.box for p in props]).reshape(-1, 6)
    if not np.all(np.isfinite(boxes)) or np.any(boxes[:, 3:] < 0):
        raise SceneReadError("proposals_invalid", "proposal boxes must be finite with non-negative sizes")
    return props


def snap(box: list[float], proposals: list[Proposal], *, bounds: tuple[list[float], list[float]] | None = None,
         min_iou: float = SNAP_MIN_IOU) -> tuple[Proposal, float] | None:
    """The proposal of highest IoU with `box` (first on ties) if above `min_iou`; None keeps the box.

    `bounds` (min, max corners of the scene) drops proposals that reach outside it, like the reference's
    restriction to boxes within the scan's extent.
    """
    if not proposals:
        return None
    boxes = np.array([p.box for p in proposals])
    ious = iou_3d_many(box, boxes)
    if bounds is not None:
        lo, hi = np.asarray(bounds[0]), np.asarray(bounds[1])
        inside = np.all(boxes[:, :3] - boxes[:, 3:] / 2 >= lo, axis=1) & np.all(boxes[:, :3] + boxes[:, 3:] / 2 <= hi,
                                                                                axis=1)
        ious = np.where(inside, ious, -1.0)
    best = int(np.argmax(ious))
    return (proposals[best], float(ious[best])) if ious[best] > min_iou else None


def snapped_box(data_root: Path, scene: SceneModel, box: list[float]) -> SnappedBox | None:
    """The result's `snapped_box`: `box` snapped to the scene's registered proposals (None without a match).

    The file was checked at registration; should it have become unreadable since, the result simply has no
    snapped box (logged) rather than the job failing.
    """
    if scene.proposals is None:
        return None
    try:
        proposals = load_proposals(data_root / scene.proposals)
    except SceneReadError as exc:
        log.warning("proposals of %s unusable: %s", scene.scene_id, exc.message)
        return None
    bounds = None if scene.bounds is None else (scene.bounds.min, scene.bounds.max)
    match = snap(box, proposals, bounds=bounds)
    if match is None:
        return None
    prop, iou = match
    return SnappedBox(proposal_id=prop.proposal_id, label=prop.label, score=prop.score, box=list(prop.box),
                      iou=min(1.0, iou))


__all__ = ["SNAP_MIN_IOU", "Proposal", "load_proposals", "snap", "snapped_box"]
