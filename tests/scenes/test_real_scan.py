"""The reader on the real ScanNet scan: its frames, fused in the aligned frame, land inside the GT boxes."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tab_scenes.readers import read_scene

pytestmark = pytest.mark.shared_data


def test_fused_frames_fall_inside_gt_boxes(shared_data: Path) -> None:
    scene = read_scene(shared_data, "scannet-frames/scene0050_00", max_frames=30)
    assert len(scene.valid_frames) == 30 and scene.layout == "tab"
    k = scene.depth_intrinsics
    v, u = np.mgrid[0 : k.height : 4, 0 : k.width : 4]
    align = np.array(scene.axis_alignment)
    pts = []
    for frame in scene.valid_frames:
        z = cv2.imread(str(shared_data / frame.depth), cv2.IMREAD_UNCHANGED)[v, u] / scene.depth_scale
        ok = z > 0
        cam = np.stack([(u[ok] - k.cx) / k.fx * z[ok], (v[ok] - k.cy) / k.fy * z[ok], z[ok], np.ones(ok.sum())])
        pts.append((align @ np.array(frame.pose_c2w) @ cam)[:3].T)
    p = np.concatenate(pts)
    boxes = json.loads((shared_data / "scannet-gt/scene0050_00/objects_gt_aabb.json").read_text())["objects"]
    inside = np.zeros(len(p), dtype=bool)
    margin = 0.02  # the sensor's depth noise at 1-4 m is about 1 cm; the boxes are tight mesh bounds
    for b in boxes:
        inside |= np.all((p >= np.array(b["min"]) - margin) & (p <= np.array(b["max"]) + margin), axis=1)
    assert inside.mean() >= 0.99, inside.mean()
