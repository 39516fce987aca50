"""The metric rules against hand-computed cases: IoU (both forms), rounding, both unique rules, Nr3D snapping."""

from __future__ import annotations

import numpy as np
import pytest

from tab_eval import metrics
from tab_eval.datasets import SceneGT
from tab_eval.records import ResultRecord
from tab_eval.scoring import score, score_nr3d


def scanrefer_corners(center: list[float], size: list[float]) -> np.ndarray:
    """ScanRefer's `construct_bbox_corners`, written out independently of tab_eval."""
    sx, sy, sz = size
    x = [sx / 2, sx / 2, -sx / 2, -sx / 2, sx / 2, sx / 2, -sx / 2, -sx / 2]
    y = [sy / 2, -sy / 2, -sy / 2, sy / 2, sy / 2, -sy / 2, -sy / 2, sy / 2]
    z = [sz / 2, sz / 2, sz / 2, sz / 2, -sz / 2, -sz / 2, -sz / 2, -sz / 2]
    return np.stack([x, y, z], axis=1) + np.asarray(center)


def rec(iou: float | None, type_: str = "multiple", **kw: object) -> ResultRecord:
    box = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
    fields = {
        "scene_id": "s",
        "object_id": 1,
        "query": "q",
        "type": type_,
        "gt_bbox": box,
        "pred_bbox": "N/A" if iou is None else box,
        "iou": 0.0 if iou is None else iou,
    }
    fields.update(kw)
    return ResultRecord.model_validate(fields)


def test_iou_hand_computed_cases() -> None:
    unit = [0, 0, 0, 1, 1, 1]
    assert metrics.iou_3d(unit, unit) == pytest.approx(1.0)
    assert metrics.iou_3d(unit, [0.5, 0, 0, 1, 1, 1]) == pytest.approx(0.5 / 1.5)
    assert metrics.iou_3d(unit, [0, 0, 0, 2, 2, 2]) == pytest.approx(1 / 8)
    assert metrics.iou_3d(unit, [3, 0, 0, 1, 1, 1]) == 0.0
    assert metrics.iou_3d([0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]) == 0.0  # empty union


def test_iou_equals_scanrefer_corner_iou_on_random_boxes() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        a = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(0.05, 1.5, 3)])
        b = np.concatenate([a[:3] + rng.normal(0, 0.3, 3), rng.uniform(0.05, 1.5, 3)])
        ours = metrics.iou_3d(a, b)
        ref = metrics.iou_3d_corners(
            scanrefer_corners(list(a[:3]), list(a[3:])), scanrefer_corners(list(b[:3]), list(b[3:]))
        )
        assert ours == pytest.approx(ref, abs=1e-12)
        assert metrics.iou_3d(b, a) == pytest.approx(ours, abs=1e-12)
        np.testing.assert_allclose(metrics.corners_to_box(metrics.box_to_corners(a)), a, atol=1e-12)


def test_rounding_is_half_up_on_the_decimal_string() -> None:
    # the three raw IoUs that rounding lifts to 0.50 (docs/reference-code.md#evaluation)
    assert [metrics.round_iou(v) for v in (0.4959, 0.498, 0.498)] == [0.5, 0.5, 0.5]
    assert metrics.round_iou(0.495) == 0.5  # Decimal(str(.)) keeps the written 5: half up
    assert metrics.round_iou(0.4949) == 0.49
    assert metrics.round_iou(0.245) == 0.25
    ious = [0.4959, 0.498, 0.6, None]
    assert metrics.acc_at(ious, 0.5, rounded=True) == 0.75
    assert metrics.acc_at(ious, 0.5) == 0.25
    assert metrics.mean_iou([0.5, None]) == 0.25  # N/A counts as IoU 0


def test_raw_label_rule_and_official_rule_disagree_where_the_reference_notes_say() -> None:
    labels = ["wall", "chair", "chair", "office chair", "table", "trash can"]
    to_nyu40 = {"chair": "chair", "office chair": "chair", "table": "table", "trash can": "garbagebin", "wall": "wall"}
    assert metrics.is_unique_raw_label("office chair", labels)
    assert not metrics.is_unique_scanrefer(3, labels, to_nyu40)  # 18-class 'chair' x3
    assert not metrics.is_unique_raw_label("chair", labels)
    assert metrics.is_unique_raw_label("trash_can", labels)
    assert metrics.is_unique_raw_label("table", labels) and metrics.is_unique_scanrefer(4, labels, to_nyu40)
    assert metrics.is_unique_raw_label("piano", labels)  # the reference: count 0 is not 'multiple'


def test_official_rule_counts_only_objects_scanrefer_annotates() -> None:
    """ScanRefer's lookup never sees walls, floors or ceilings (NYU40 1, 2, 22): they are no distractors."""
    labels = ["wall", "floor", "ceiling", "trash can", "chair", "lamp"]
    to_nyu40 = {"wall": "wall", "floor": "floor", "ceiling": "ceiling", "trash can": "garbagebin",
                "chair": "chair", "lamp": "lamp"}  # fmt: skip
    assert metrics.is_unique_scanrefer(4, labels, to_nyu40)
    assert not metrics.is_unique_scanrefer(3, labels, to_nyu40)  # 'others' like the lamp, not like the wall
    assert metrics.is_unique_scanrefer(3, labels[:5], to_nyu40)  # the wall, floor and ceiling are 'others' too
    assert not metrics.is_scanrefer_annotated("ceiling", to_nyu40) and metrics.is_scanrefer_annotated("lamp", {})
    # with ScanRefer's annotations at hand, only the objects they describe count (the lamp, id 5, is not one)
    assert metrics.is_unique_scanrefer(3, labels, to_nyu40, annotated={3, 4})
    assert not metrics.is_unique_scanrefer(3, labels, to_nyu40, annotated={3, 4, 5})


def test_scanrefer_splits_rounding_and_na_rows() -> None:
    rows = [
        rec(0.498, "unique", type_scanrefer="multiple"),
        rec(0.7, "unique", type_scanrefer="unique"),
        rec(0.3, "multiple", type_scanrefer="multiple"),
        rec(None, "multiple", type_scanrefer="multiple"),
    ]
    flat = score(rows, benchmark="scanrefer").flat
    assert flat["scanrefer_overall_n"] == 4
    assert flat["scanrefer_overall_acc50_rounded"] == 0.5
    assert flat["scanrefer_overall_acc50_raw"] == 0.25
    assert flat["scanrefer_overall_acc25_raw"] == 0.75  # the N/A row stays in the denominator
    assert flat["scanrefer_unique_rawlabel_acc50_rounded"] == 1.0
    assert flat["scanrefer_unique_rawlabel_acc50_raw"] == 0.5
    assert flat["scanrefer_unique_official_n"] == 1 and flat["scanrefer_unique_official_acc50_raw"] == 1.0
    assert flat["scanrefer_multiple_official_acc50_rounded"] == pytest.approx(1 / 3)
    assert flat["scanrefer_overall_mean_iou_raw"] == pytest.approx(1.498 / 4)
    assert flat["scanrefer_fail_no_box"] == 1 and flat["scanrefer_fail_poor_extent"] == 0


def test_official_lookup_overrides_missing_column() -> None:
    rows = [rec(0.6, "unique"), rec(0.1, "unique", object_id=2)]
    flat = score(rows, official={("s", 1): True, ("s", 2): False}, benchmark="scanrefer").flat
    assert flat["scanrefer_unique_official_n"] == 1 and flat["scanrefer_multiple_official_n"] == 1
    assert "scanrefer_unique_official_n" not in score(rows, benchmark="scanrefer").flat  # no rule, no column


def _door_scene() -> SceneGT:
    """A wall (id 0) with two thin doors in it (ids 1, 2) and a chair (id 3)."""
    boxes = np.array(
        [
            [0.0, 0.0, 1.0, 0.2, 6.0, 2.0],  # wall
            [0.0, -1.0, 1.0, 0.1, 1.0, 2.0],  # door 1
            [0.0, 1.5, 1.0, 0.1, 1.0, 2.0],  # door 2
            [2.0, 0.0, 0.5, 0.5, 0.5, 1.0],  # chair
        ]
    )
    return SceneGT("s", ["wall", "door", "door", "chair"], boxes)


def test_nr3d_snapping_includes_walls_and_falls_back_to_nearest_centre() -> None:
    scene = _door_scene()
    fat_door = [0.0, -1.0, 1.0, 0.2, 1.6, 2.0]  # door 1 inside it: IoU 0.31, above the wall's 0.27
    iou_door = metrics.iou_3d(fat_door, scene.boxes[1])
    iou_wall = metrics.iou_3d(fat_door, scene.boxes[0])
    assert iou_door == pytest.approx(0.2 / 0.64) and iou_wall == pytest.approx(0.64 / 2.4)
    assert metrics.snap_to_gt(fat_door, scene.boxes) == 1
    slab = [0.0, -0.5, 1.0, 0.2, 3.0, 2.0]  # overlaps door 1 (IoU 0.2/1.2) but the wall more (1.2/2.4)
    assert metrics.iou_3d(slab, scene.boxes[1]) == pytest.approx(0.2 / 1.2)
    assert metrics.snap_to_gt(slab, scene.boxes) == 0
    assert metrics.snap_to_gt(slab, scene.boxes[1:]) == 0  # without the wall it would snap to door 1 (index 0)
    far = [2.0, -0.4, 3.5, 0.1, 0.1, 0.1]  # touches nothing: nearest centre is the chair
    assert metrics.snap_to_gt(far, scene.boxes) == 3
    gaps = scene.boxes.copy()
    gaps[3] = np.nan  # an id with no box never wins
    assert metrics.snap_to_gt(far, gaps) in (0, 1, 2)
    assert metrics.snap_to_gt(far, np.zeros((0, 6))) is None


def test_nr3d_accuracy_per_split_with_na_rows() -> None:
    scene = _door_scene()
    gt = {"s": scene}
    rows = [
        rec(0.3, object_id=1, pred_bbox=[0.0, -1.0, 1.0, 0.2, 1.6, 2.0], easy_or_hard="easy", dep_or_indep="dep"),
        rec(0.16, object_id=1, pred_bbox=[0.0, -0.5, 1.0, 0.2, 3.0, 2.0], easy_or_hard="easy", dep_or_indep="indep"),
        rec(0.0, object_id=3, pred_bbox=[2.0, -0.4, 3.5, 0.1, 0.1, 0.1], easy_or_hard="hard", dep_or_indep="indep"),
        rec(None, object_id=2, easy_or_hard="hard", dep_or_indep="dep"),
    ]
    flat = score_nr3d(rows, gt, "nr3d").flat
    assert flat["nr3d_overall_acc"] == 0.5  # rows 1 and 3 snap to their target; row 2 to the wall
    assert flat["nr3d_easy_acc"] == 0.5 and flat["nr3d_hard_acc"] == 0.5
    assert flat["nr3d_dep_acc"] == 0.5 and flat["nr3d_indep_acc"] == 0.5
    assert flat["nr3d_hard_n"] == 2  # the N/A row stays in its split's denominator
    assert flat["nr3d_overall_acc25_raw"] == 0.25


def test_referit3d_easy_and_view_dependence_rules() -> None:
    assert metrics.is_easy(1) and metrics.is_easy(2) and not metrics.is_easy(3)
    for text in ("the chair on the left", "Facing the bed, pick the lamp", "the leftmost door", "in front of it"):
        assert metrics.is_view_dependent(metrics.tokenize(text)), text
    for text in ("the lefty chair", "the chair next to the table", "the frontal door"):
        assert not metrics.is_view_dependent(metrics.tokenize(text)), text


def test_failure_taxonomy() -> None:
    assert metrics.classify_failure(None) is metrics.Failure.no_box
    assert metrics.classify_failure(0.0) is metrics.Failure.wrong_instance
    assert metrics.classify_failure(0.1) is metrics.Failure.poor_extent
    assert metrics.classify_failure(0.25) is None
