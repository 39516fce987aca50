"""Independent check of the frame conventions: fusing GT-masked depth reproduces every object's box."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from tab_schemas.scene import SceneModel


def _box_iou(a_min: np.ndarray, a_max: np.ndarray, b_min: np.ndarray, b_max: np.ndarray) -> float:
    inter = np.prod(np.clip(np.minimum(a_max, b_max) - np.maximum(a_min, b_min), 0, None))
    union = np.prod(a_max - a_min) + np.prod(b_max - b_min) - inter
    return float(inter / union)


def _fused_boxes(root: Path, scene: SceneModel) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per object id, min/max of all its back-projected depth points in the aligned frame (plain numpy)."""
    kd, kc = scene.depth_intrinsics, scene.color_intrinsics
    u, v = np.meshgrid(np.arange(kd.width), np.arange(kd.height))
    uc = np.rint((u - kd.cx) / kd.fx * kc.fx + kc.cx).astype(int)
    vc = np.rint((v - kd.cy) / kd.fy * kc.fy + kc.cy).astype(int)
    inside = (uc >= 0) & (uc < kc.width) & (vc >= 0) & (vc < kc.height)
    uc, vc = uc.clip(0, kc.width - 1), vc.clip(0, kc.height - 1)
    align = np.array(scene.axis_alignment)
    boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for frame in scene.valid_frames:
        z = cv2.imread(str(root / frame.depth), cv2.IMREAD_UNCHANGED).astype(np.float64) / scene.depth_scale
        inst = cv2.imread(str(root / scene.ground_truth / "instances" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED)
        label = inst[vc, uc].astype(int) - 1
        ok = (z > 0) & (label >= 0) & inside
        cam = np.stack([(u[ok] - kd.cx) / kd.fx * z[ok], (v[ok] - kd.cy) / kd.fy * z[ok], z[ok], np.ones(ok.sum())])
        pts = (align @ np.array(frame.pose_c2w) @ cam)[:3].T
        ids = label[ok]
        for oid in np.unique(ids):
            p = pts[ids == oid]
            lo, hi = p.min(axis=0), p.max(axis=0)
            if oid in boxes:
                lo, hi = np.minimum(lo, boxes[oid][0]), np.maximum(hi, boxes[oid][1])
            boxes[int(oid)] = (lo, hi)
    return boxes


def test_fused_gt_masked_depth_reproduces_every_box(synthetic_root: Path, synth_clean: SceneModel) -> None:
    gt = json.loads((synthetic_root / synth_clean.ground_truth / "objects.json").read_text())
    fused = _fused_boxes(synthetic_root, synth_clean)
    checked = {}
    for obj in gt["objects"]:
        if obj["structural"] or min(obj["size"]) <= 0.10:
            continue
        c, s = np.array(obj["center"]), np.array(obj["size"])
        assert obj["id"] in fused, f"{obj['label']} {obj['id']} never seen"
        checked[f"{obj['label']}#{obj['id']}"] = _box_iou(c - s / 2, c + s / 2, *fused[obj["id"]])
    assert len(checked) >= 10
    assert min(checked.values()) >= 0.95, {k: round(v, 3) for k, v in checked.items() if v < 0.95}
