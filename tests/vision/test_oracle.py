"""The oracle simulator on the mini scene: exact answers when clean, seeded imperfections when configured."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tab_scenes.store import load_scene
from tab_sim.mini_scene import LAYOUT, MINI_ID, instance_map
from tab_vision.backends.base import FrameInput, PointQuery
from tab_vision.backends.oracle import OracleBackend, OracleConfig, match_class


def _frames(root: Path, *idx: int) -> list[FrameInput]:
    scene = load_scene(root, MINI_ID)
    return [FrameInput(root, scene, scene.frames[i]) for i in idx]


@pytest.mark.parametrize(
    ("prompt", "expected"),
    [("chair", "chair"), ("Chairs", "chair"), ("red chair", "chair"), ("the trash cans", "trash can"),
     ("can", None), ("armchair", None), ("boxes", "box"), ("shelves", "shelf"), ("TVs", "tv"), ("", None)],
)
def test_match_class_is_case_plural_and_attribute_insensitive(prompt: str, expected: str | None) -> None:
    assert match_class(prompt, ["chair", "table", "trash can", "box", "shelf", "wall", "tv"]) == expected


def test_text_segmentation_returns_exactly_the_visible_instances_with_exact_masks(mini_root: Path) -> None:
    oracle = OracleBackend(OracleConfig(profile="perfect"))
    frames = _frames(mini_root, 0, 1, 2)
    results = oracle.segment(frames, "red chair", 0.5, with_masks=True)
    for frame, dets in zip(frames, results, strict=True):
        inst = instance_map(frame.record.index)
        want = sorted(oid for oid in LAYOUT[frame.record.index] if oid in (0, 1))
        got = sorted(int(np.unique(inst[d.mask])[0]) - 1 for d in dets)
        assert got == want
        for d in dets:
            oid = int(np.unique(inst[d.mask])[0]) - 1
            assert np.array_equal(d.mask, inst == oid + 1)
            x1, y1, x2, y2 = LAYOUT[frame.record.index][oid]
            assert d.box_xyxy == (x1, y1, x2, y2)
            assert d.label == "chair" and d.score == pytest.approx(0.9)


def test_threshold_above_the_score_finds_nothing(mini_root: Path) -> None:
    perfect = OracleBackend(OracleConfig(profile="perfect"))
    assert perfect.segment(_frames(mini_root, 0), "chair", 0.95, with_masks=False) == [[]]


def test_point_prompt_returns_the_instance_under_the_point(mini_root: Path) -> None:
    oracle = OracleBackend(OracleConfig(profile="perfect"))
    frames = _frames(mini_root, 0, 0, 0, 1)
    queries = [PointQuery(points=[(130, 150)], labels=[1]),  # chair 1
               PointQuery(points=[(200, 150)], labels=[1]),  # table
               PointQuery(points=[(300, 230)], labels=[1]),  # background
               PointQuery(box_xyxy=(190, 70, 290, 230))]     # chair 0 in frame 1
    dets = oracle.segment_points(frames, queries)
    assert dets[2] is None
    for det, frame, oid in ((dets[0], 0, 1), (dets[1], 0, 2), (dets[3], 1, 0)):
        assert det is not None
        assert np.array_equal(det.mask, instance_map(frame) == oid + 1)


def test_imperfections_are_deterministic_and_shape_the_masks(mini_root: Path) -> None:
    frames = _frames(mini_root, 0)
    clean = OracleBackend(OracleConfig(profile="perfect")).segment(frames, "table", 0.0, True)[0][0]
    dilated = OracleBackend(OracleConfig(profile="perfect", mask_px=3)).segment(frames, "table", 0.0, True)[0][0]
    eroded = OracleBackend(OracleConfig(profile="perfect", mask_px=-3)).segment(frames, "table", 0.0, True)[0][0]
    assert eroded.area < clean.area < dilated.area
    assert not (eroded.mask & ~clean.mask).any()
    spill = OracleBackend(OracleConfig(profile="perfect", spill_px=5)).segment(frames, "table", 0.0, True)[0][0]
    inst = instance_map(0)
    spilled = spill.mask & ~clean.mask
    assert spilled.any() and set(np.unique(inst[spilled])) <= {2}  # only into the touching chair 1 (id+1 = 2)

    noisy = OracleConfig(profile="perfect", miss_rate=0.5, false_positive_rate=1.0, score_jitter=0.2, seed=7)
    a = OracleBackend(noisy).segment(_frames(mini_root, 0, 1, 2), "chair", 0.0, True)
    b = OracleBackend(noisy).segment(_frames(mini_root, 0, 1, 2), "chair", 0.0, True)
    assert [[(d.score, d.box_xyxy) for d in f] for f in a] == [[(d.score, d.box_xyxy) for d in f] for f in b]
    assert all(any(d.score == pytest.approx(0.6, abs=0.21) for d in f) for f in a)  # one false positive per frame
    never = OracleBackend(OracleConfig(profile="perfect", miss_rate=1.0)).segment(_frames(mini_root, 0), "chair", 0.0,
                                                                                True)
    assert never == [[]]
