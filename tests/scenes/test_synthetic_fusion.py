"""Independent check of the frame conventions: fusing GT-masked depth reproduces every object's box."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tab_scenes.boxes import iou_3d_many
from tab_schemas.scene import SceneModel
from tests.scenes.fusion import fused_boxes


def test_fused_gt_masked_depth_reproduces_every_box(synthetic_root: Path, synth_clean: SceneModel) -> None:
    gt = json.loads((synthetic_root / synth_clean.ground_truth / "objects.json").read_text())
    fused = fused_boxes(synthetic_root, synth_clean, synth_clean)
    checked = {}
    for obj in gt["objects"]:
        if obj["structural"] or min(obj["size"]) <= 0.10:
            continue
        c, s = np.array(obj["center"]), np.array(obj["size"])
        assert obj["id"] in fused, f"{obj['label']} {obj['id']} never seen"
        lo, hi = fused[obj["id"]]
        checked[f"{obj['label']}#{obj['id']}"] = float(iou_3d_many([*c, *s], [[*(lo + hi) / 2, *(hi - lo)]])[0])
    assert len(checked) >= 10
    assert min(checked.values()) >= 0.95, {k: round(v, 3) for k, v in checked.items() if v < 0.95}
