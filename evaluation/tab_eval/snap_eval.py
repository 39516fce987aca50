"""`python -m tab_eval.snap_eval`: reconstructed vs proposal-snapped boxes on the real scan, per proposal file.

For every object ScanRefer describes in scene0050_00 (../shared/data), the geometry service reconstructs a box
from oracle masks spilled by 8 px (the bench's masks: a realistic segmentation error, no model needed); the box is
then snapped (`tab_scenes.proposals.snap`, the reference's IoU > 0.25 rule) to each proposal file of the scene.
Last stdout line: one JSON object with Acc@0.25/0.5 and mean IoU of both boxes per file.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from tab_eval import metrics
from tab_eval.oracle_masks import write_oracle_masks
from tab_eval.real_scan import SCENE, SHARED_DATA, Box, gt_boxes, register_in_place
from tab_geometry.service import GeometryService
from tab_scenes.proposals import load_proposals, snap
from tab_schemas.geometry import BBoxRequest, ReconstructRequest

PROPOSAL_FILES = (
    "spazer_pred_boxes_scanrefer.json",
    "spazer_pred_boxes_nr3d.json",
    "pred_instances_transcrib3d_3dvista200c.json",
)


def _targets() -> dict[int, Box]:
    queries = json.loads((SHARED_DATA / "language" / SCENE / f"scanrefer_val_{SCENE}.json").read_text())
    ids = {int(q["object_id"]) for q in queries}
    return {oid: box for oid, box in gt_boxes().items() if oid in ids}


def reconstruct(root: Path, targets: dict[int, Box]) -> dict[int, list[float] | None]:
    svc = GeometryService(root)
    masks = write_oracle_masks(root, svc, SCENE, targets, dilate_px=8)
    out: dict[int, list[float] | None] = {}
    for oid, frames in masks.items():
        cloud = f"jobs/snap/{oid}.ply"
        rec = svc.reconstruct(ReconstructRequest(scene_id=SCENE, frames=frames, out=cloud)) if frames else None
        box = svc.bbox(BBoxRequest(cloud=cloud)).aabb if rec is not None and rec.status == "ok" else None
        out[oid] = None if box is None else box.as_list()
    return out


def _stats(prefix: str, ious: list[float | None]) -> dict[str, float]:
    return {f"{prefix}_acc25": metrics.acc_at(ious, 0.25), f"{prefix}_acc50": metrics.acc_at(ious, 0.5),
            f"{prefix}_mean_iou": metrics.mean_iou(ious)}


def evaluate(boxes: dict[int, list[float] | None], targets: dict[int, Box],
             files: tuple[str, ...] = PROPOSAL_FILES) -> dict[str, float | int]:
    """Per proposal file: both boxes' scores against GT, and how often snapping changed the box."""
    gt = {oid: [*((lo + hi) / 2), *(hi - lo)] for oid, (lo, hi) in targets.items()}
    raw = [None if boxes[o] is None else metrics.iou_3d(boxes[o], gt[o]) for o in sorted(boxes)]
    result: dict[str, float | int] = {"objects": len(boxes), **_stats("reconstructed", raw)}
    for name in files:
        proposals = load_proposals(SHARED_DATA / "scannet-gt" / SCENE / name)
        snapped: list[float | None] = []
        changed = 0
        for oid in sorted(boxes):
            box = boxes[oid]
            match = None if box is None else snap(box, proposals)
            changed += match is not None
            final = box if match is None else list(match[0].box)
            snapped.append(None if final is None else metrics.iou_3d(final, gt[oid]))
        key = Path(name).stem
        result |= _stats(f"snapped_{key}", snapped) | {f"snapped_{key}_changed": changed}
    return result


def main() -> int:
    if not (SHARED_DATA / "scannet-frames" / SCENE).is_dir():
        print(json.dumps({"skipped": "no ../shared/data"}))
        return 0
    targets = _targets()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        register_in_place(root)
        boxes = reconstruct(root, targets)
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in evaluate(boxes, targets).items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
