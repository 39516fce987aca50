"""Synthetic scenes with oracle masks from the ground-truth instance images: the Build's accuracy end to end."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tab_eval.metrics import iou_3d
from tab_geometry.service import GeometryService
from tab_scenes.groundtruth import load_ground_truth, load_instance_mask, load_visible
from tab_schemas.geometry import BBoxRequest, MaskedFrame, ReconstructRequest
from tab_schemas.scene import SceneModel

MIN_SIZE_M = 0.2
MIN_PIXELS = 400


def _ious(root: Path, scene: SceneModel, spill_px: int) -> dict[int, float]:
    """IoU of reconstruct + bbox per non-structural object over 20 cm, from oracle masks spilled by `spill_px`."""
    svc = GeometryService(root)
    objects = [o for o in load_ground_truth(root, scene).objects if not o.structural and max(o.size) > MIN_SIZE_M]
    wanted = {o.id for o in objects}
    visible = load_visible(root, scene)
    frames: dict[int, list[MaskedFrame]] = {o.id: [] for o in objects}
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * spill_px + 1, 2 * spill_px + 1))
    for record in scene.valid_frames:
        ids = wanted & set(visible.get(record.index, []))
        if not ids:
            continue
        inst = load_instance_mask(root, scene, record)
        for oid in ids:
            mask = (inst == oid + 1).astype(np.uint8) * 255
            if np.count_nonzero(mask) < MIN_PIXELS:
                continue
            if spill_px:
                mask = cv2.dilate(mask, disc)
            ref = f"jobs/synth/{scene.scene_id}/{spill_px}/{oid}/{record.index:05d}.png"
            (root / ref).parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / ref), mask)
            frames[oid].append(MaskedFrame(frame=record.index, mask=ref))
    ious = {}
    for obj in objects:
        out = f"jobs/synth/{scene.scene_id}/{spill_px}/{obj.id}.ply"
        rec = svc.reconstruct(ReconstructRequest(scene_id=scene.scene_id, frames=frames[obj.id], out=out))
        box = svc.bbox(BBoxRequest(cloud=out)).aabb if rec.status == "ok" else None
        ious[obj.id] = iou_3d(box.as_list(), [*obj.center, *obj.size]) if box else 0.0
    print(f"{scene.scene_id} spill {spill_px}px IoU:", {k: round(v, 3) for k, v in ious.items()})
    return ious


@pytest.mark.slow
def test_clean_sensor_oracle_masks_reach_iou_09_on_90_percent(synthetic_root: Path, synth_clean: SceneModel) -> None:
    ious = _ious(synthetic_root, synth_clean, spill_px=0)
    assert len(ious) >= 5
    assert np.mean([v >= 0.9 for v in ious.values()]) >= 0.9, ious


@pytest.mark.slow
def test_noisy_sensor_with_6px_spill_reaches_iou_07_on_80_percent(
    synthetic_root: Path, synth_noisy: SceneModel
) -> None:
    ious = _ious(synthetic_root, synth_noisy, spill_px=6)
    assert len(ious) >= 5
    assert np.mean([v >= 0.7 for v in ious.values()]) >= 0.8, ious
