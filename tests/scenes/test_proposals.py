"""Proposal files in the formats of ../shared/data/scannet-gt, the snapping rule, and registration's check."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tab_scenes.errors import SceneReadError
from tab_scenes.proposals import Proposal, load_proposals, snap
from tab_scenes.readers import read_scene

REAL = "scene0050_00"


def _p(pid: int, box: list[float]) -> Proposal:
    return Proposal(pid, "chair", 0.9, tuple(box))


def test_snap_takes_the_best_proposal_above_a_quarter_iou() -> None:
    box = [0.0, 0.0, 0.5, 1.0, 1.0, 1.0]
    props = [_p(0, [0.6, 0.0, 0.5, 1.0, 1.0, 1.0]),  # IoU 0.4/1.6 = 0.25: not above the bar
             _p(1, [0.2, 0.0, 0.5, 1.0, 1.0, 1.0]),  # IoU 0.8/1.2
             _p(2, [5.0, 0.0, 0.5, 1.0, 1.0, 1.0])]  # fmt: skip
    match = snap(box, props)
    assert match is not None and match[0].proposal_id == 1 and match[1] == pytest.approx(0.8 / 1.2)
    assert snap(box, props[:1]) is None and snap(box, props[2:]) is None and snap(box, []) is None
    # a proposal reaching outside the scene's bounds is never taken
    assert snap(box, props, bounds=([-1.0, -1.0, 0.0], [0.6, 1.0, 2.0])) is None


def test_every_format_reads_to_the_same_boxes(tmp_path: Path) -> None:
    boxes = np.array([[1.0, 2.0, 0.5, 0.4, 0.6, 1.0], [0.0, 0.0, 1.0, 2.0, 2.0, 2.0]])
    lookup = [{"bbox_id": i, "target": "chair", "bbox_3d": b.tolist()} for i, b in enumerate(boxes)]
    objects = {"scene_id": "s", "objects": [
        {"id": i, "label": "chair", "score": 0.5, "min": (b[:3] - b[3:] / 2).tolist(),
         "max": (b[:3] + b[3:] / 2).tolist(), "centroid": [9, 9, 9]} for i, b in enumerate(boxes)]}  # fmt: skip
    (tmp_path / "lookup.json").write_text(json.dumps(lookup))
    (tmp_path / "objects.json").write_text(json.dumps(objects))
    np.save(tmp_path / "aligned_bbox.npy", np.hstack([boxes, [[5, 0], [7, 1]]]))
    for name in ("lookup.json", "objects.json", "aligned_bbox.npy"):
        props = load_proposals(tmp_path / name)
        assert [p.proposal_id for p in props] == [0, 1]
        assert np.allclose([p.box for p in props], boxes), name


@pytest.mark.parametrize("content", ['{"objects": 3}', "[{\"bbox_3d\": [1, 2]}]", "not json",
                                     '[{"bbox_3d": [0, 0, 0, 1, 1, NaN]}]', '[{"bbox_3d": [0, 0, 0, 1, -1, 1]}]'])
def test_broken_proposal_files_are_refused_at_registration(data_root: Path, small_scan: Path, content: str) -> None:
    (small_scan / "props.json").write_text(content)
    with pytest.raises(SceneReadError) as err:
        read_scene(data_root, "scenes/small_scan", proposals="scenes/small_scan/props.json")
    assert err.value.code == "proposals_invalid"
    with pytest.raises(SceneReadError) as err:
        read_scene(data_root, "scenes/small_scan", proposals="../outside.json")
    assert err.value.code == "invalid_path"


def test_registration_keeps_the_proposals_reference(data_root: Path, small_scan: Path) -> None:
    (small_scan / "props.json").write_text(json.dumps([{"bbox_id": 0, "bbox_3d": [0, 0, 0, 1, 1, 1]}]))
    scene = read_scene(data_root, "scenes/small_scan", proposals="scenes/small_scan/props.json")
    assert scene.proposals == "scenes/small_scan/props.json"


@pytest.mark.shared_data
def test_real_proposal_files_snap_gt_boxes_to_their_objects(shared_data: Path) -> None:
    """The real files parse; SPAZER's Nr3D table holds GT boxes (docs/reference-code.md#evaluation), so a GT box
    snaps to its own id there; Mask3D-style and Transcrib3D predictions snap the ottoman to an ottoman-sized box."""
    folder = shared_data / "scannet-gt" / REAL
    objects = json.loads((folder / "objects_gt_aabb.json").read_text())["objects"]
    gt = {o["id"]: [*o["center"], *o["size"]] for o in objects}
    nr3d = load_proposals(folder / "spazer_pred_boxes_nr3d.json")
    assert len(nr3d) >= 10
    for p in nr3d:  # each table box is some object's GT box: the GT box snaps back onto it
        oid = next(i for i, b in gt.items() if np.allclose(b, p.box, atol=1e-3))
        match = snap(gt[oid], nr3d)
        assert match is not None and match[1] > 0.99 and np.allclose(match[0].box, gt[oid], atol=1e-3)
    for name in ("spazer_pred_boxes_scanrefer.json", "pred_instances_transcrib3d_3dvista200c.json"):
        match = snap(gt[11], load_proposals(folder / name))
        assert match is not None and match[1] > 0.5 and match[0].label == "ottoman", (name, match)
