"""Procedural rooms and trajectories: classes, stacking, no interpenetration, handheld-like motion."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from tab_sim.render import Renderer
from tab_sim.room import generate_room
from tab_sim.trajectory import scan_trajectory

SEEDS = range(8)


def _boxes(seed: int) -> tuple[list, dict[int, tuple[np.ndarray, np.ndarray]]]:
    room = generate_room(np.random.default_rng(seed))
    return room.objects, Renderer(room).boxes


def test_rooms_have_many_classes_and_repeated_instances() -> None:
    union: set[str] = set()
    repeated = 0
    for seed in SEEDS:
        objects, _ = _boxes(seed)
        counts = Counter(o.label for o in objects if not o.structural)
        union |= set(counts)
        repeated += sum(n >= 2 for n in counts.values()) >= 2
        assert len(counts) >= 10
        assert {"door", "window", "wall", "floor"} <= {o.label for o in objects if o.structural}
    assert len(union) >= 15
    assert repeated >= len(SEEDS) * 3 // 4


@pytest.mark.parametrize("seed", SEEDS)
def test_objects_rest_on_supports_and_never_interpenetrate(seed: int) -> None:
    objects, boxes = _boxes(seed)
    furniture = [o for o in objects if not o.structural]
    assert any(o.parent_id is not None for o in furniture)
    for o in furniture:
        lo = boxes[o.id][0]
        if o.parent_id is None:
            assert lo[2] == pytest.approx(0.0, abs=1e-6), o.label
        else:
            parent = next(p for p in objects if p.id == o.parent_id)
            tops = [q.center[2] + q.size[2] / 2 for q in parent.parts]
            assert min(abs(lo[2] - t) for t in tops) < 1e-6, (o.label, parent.label)
    for i, a in enumerate(furniture):
        for b in furniture[i + 1 :]:
            if a.parent_id == b.id or b.parent_id == a.id:
                continue
            (alo, ahi), (blo, bhi) = boxes[a.id], boxes[b.id]
            overlap = np.clip(np.minimum(ahi, bhi) - np.maximum(alo, blo), 0, None)
            assert np.prod(overlap) < 1e-6, (a.label, b.label)


def test_trajectory_is_smooth_and_stays_clear_of_furniture() -> None:
    room = generate_room(np.random.default_rng(3))
    boxes = Renderer(room).boxes
    poses = scan_trajectory(np.random.default_rng(3), room.width, room.depth, 300)
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert 0.03 <= np.median(steps) <= 0.08 and steps.max() < 0.15
    fwd = poses[:, :3, 2]
    turn = np.degrees(np.arccos(np.clip(np.sum(fwd[1:] * fwd[:-1], axis=1), -1, 1)))
    assert np.median(turn) < 6
    for r in poses[:, :3, :3]:
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.linalg.det(r) == pytest.approx(1)
    centres = poses[:, :3, 3]
    for o in room.objects:
        if o.structural:
            continue
        lo, hi = boxes[o.id]
        assert not np.any(np.all((centres > lo - 0.15) & (centres < hi + 0.15), axis=1)), o.label
