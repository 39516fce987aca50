"""Ground-truth helpers: one reading of objects, masks, visibility and queries for every consumer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tab_scenes.errors import SceneReadError
from tab_scenes.groundtruth import load_ground_truth, load_instance_mask, load_queries, load_visible
from tab_scenes.readers import read_scene


def test_masks_visibility_and_objects_agree(data_root: Path, small_scan: Path) -> None:
    scene = read_scene(data_root, "scenes/small_scan", max_frames=3)
    gt = load_ground_truth(data_root, scene)
    visible = load_visible(data_root, scene)
    assert sorted(visible) == [0, 1, 2]
    ids = {o.id for o in gt.objects}
    for frame in scene.frames:
        mask = load_instance_mask(data_root, scene, frame.index)
        assert mask.shape == (968, 1296) and mask.dtype == np.uint16
        counts = np.bincount(mask.reshape(-1))
        big = {i - 1 for i in np.nonzero(counts >= 400)[0] if i > 0}
        assert set(visible[frame.index]) == big and big <= ids
    assert load_instance_mask(data_root, scene, scene.frames[2]).sum() == load_instance_mask(data_root, scene, 2).sum()


def test_queries_and_missing_ground_truth(data_root: Path, small_scan: Path) -> None:
    scene = read_scene(data_root, "scenes/small_scan")
    queries = load_queries(data_root, scene)
    assert queries and all(q.scene_id == "small_scan" for q in queries)
    with pytest.raises(SceneReadError) as err:
        load_instance_mask(data_root, scene, 99)
    assert err.value.code == "frame_not_found"
    bare = scene.model_copy(update={"ground_truth": None})
    with pytest.raises(SceneReadError) as err:
        load_ground_truth(data_root, bare)
    assert err.value.code == "ground_truth_missing"
