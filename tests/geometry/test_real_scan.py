"""The real ScanNet scan (../shared/data; skipped when absent): oracle masks with 8 px spill, and visibility."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tab_eval import real_scan
from tab_eval.metrics import iou_3d
from tab_eval.oracle_masks import write_oracle_masks
from tab_geometry.camera import project_points, transform_points
from tab_geometry.service import GeometryService
from tab_schemas.geometry import BBoxRequest, CentroidCompleteRequest, MaskedFrame, ReconstructRequest
from tests.geometry.conftest import REAL_SCENE

pytestmark = [pytest.mark.shared_data, pytest.mark.slow]
OBJECTS = (8, 9, 10, 11, 28)


@pytest.fixture(scope="module")
def gt_boxes(shared_data: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    return {oid: box for oid, box in real_scan.gt_boxes(shared_data, REAL_SCENE).items() if oid in OBJECTS}


@pytest.fixture(scope="module")
def spill_masks(
    real_root: Path, real_service: GeometryService, gt_boxes: dict[int, tuple[np.ndarray, np.ndarray]]
) -> dict[int, list[MaskedFrame]]:
    return write_oracle_masks(real_root, real_service, REAL_SCENE, gt_boxes, dilate_px=8)


@pytest.fixture(scope="module")
def spill_ious(
    real_service: GeometryService,
    spill_masks: dict[int, list[MaskedFrame]],
    gt_boxes: dict[int, tuple[np.ndarray, np.ndarray]],
) -> dict[int, float]:
    ious = {}
    for oid, frames in spill_masks.items():
        out = f"jobs/real/{oid}.ply"
        rec = real_service.reconstruct(ReconstructRequest(scene_id=REAL_SCENE, frames=frames, out=out))
        assert rec.status == "ok"
        box = real_service.bbox(BBoxRequest(cloud=out)).aabb
        assert box is not None
        lo, hi = gt_boxes[oid]
        ious[oid] = iou_3d(box.as_list(), [*(lo + hi) / 2, *(hi - lo)])
    print("real-scan IoU with 8 px spill:", {k: round(v, 3) for k, v in ious.items()})
    return ious


def test_spilled_oracle_masks_reach_mean_iou_065_none_below_05(spill_ious: dict[int, float]) -> None:
    """The reference chain gives 0.33-0.70 here (docs/reference-code.md#fusion-check)."""
    assert np.mean(list(spill_ious.values())) >= 0.65, spill_ious
    assert min(spill_ious.values()) >= 0.5, spill_ious


def test_ottoman_visible_frames_contain_its_box_centre(
    real_service: GeometryService, spill_ious: dict[int, float], gt_boxes: dict[int, tuple[np.ndarray, np.ndarray]]
) -> None:
    resp = real_service.centroid_complete(CentroidCompleteRequest(scene_id=REAL_SCENE, cloud="jobs/real/11.ply"))
    visible = [f.frame for f in resp.frames if f.visible]
    assert len(visible) >= 30 and len(resp.selected) == 32
    _, geom = real_service.scene(REAL_SCENE)
    lo, hi = gt_boxes[11]
    inside = 0
    for index in visible:
        camera = geom.camera(index)
        cam = transform_points(camera.depth_to_color @ geom.aligned_w2c(index), ((lo + hi) / 2)[None])
        (u, v), z = project_points(cam, camera.K_color)[0][0], cam[0, 2]
        w, h = camera.color_size
        inside += bool(z > 0 and 0 <= u < w and 0 <= v < h)
    assert inside / len(visible) >= 0.95
