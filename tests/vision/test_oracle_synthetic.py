"""The oracle simulator on a generated synthetic scene (tab_sim): exactly the visible instances of a class."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from tab_schemas.groundtruth import GroundTruth
from tab_schemas.scene import SceneModel
from tab_sim.generate import MIN_VISIBLE_PIXELS
from tab_vision.backends.base import FrameInput, PointQuery
from tab_vision.backends.oracle import OracleBackend, OracleConfig


def test_text_and_point_prompts_on_the_clean_synthetic_scene(synthetic_root: Path, synth_clean: SceneModel) -> None:
    gt_dir = synthetic_root / synth_clean.ground_truth
    gt = GroundTruth.model_validate_json((gt_dir / "objects.json").read_text())
    visible = json.loads((gt_dir / "visible.json").read_text())
    label_of = {o.id: o.label for o in gt.objects}
    oracle = OracleBackend(OracleConfig(min_pixels=MIN_VISIBLE_PIXELS))
    frames = [FrameInput(synthetic_root, synth_clean, synth_clean.frames[i]) for i in range(0, 60, 6)]
    classes = sorted({o.label for o in gt.objects if not o.structural})
    checked = 0
    for cls in classes:
        for frame, dets in zip(frames, oracle.segment(frames, f"the {cls}s", 0.5, True), strict=True):
            inst = cv2.imread(str(gt_dir / "instances" / f"{frame.record.name}.png"), cv2.IMREAD_UNCHANGED)
            found = sorted(int(np.unique(inst[d.mask])[0]) - 1 for d in dets)
            assert found == sorted(i for i in visible[str(frame.record.index)] if label_of[i] == cls)
            checked += len(found)
            for d, oid in zip(dets, found, strict=True):
                ys, xs = np.nonzero(inst == oid + 1)
                k = len(ys) // 2
                (point,) = oracle.segment_points([frame], [PointQuery(points=[(xs[k], ys[k])], labels=[1])])
                assert point is not None and np.array_equal(point.mask, d.mask)
    assert checked >= 10
