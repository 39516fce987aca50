"""The real ScanNet scan in `../shared/data`, as the benchmarks, the snap evaluation and the tests use it: where it
lies, how a data root registers it in place (a `shared/` link, frames read where they are), its ground-truth
boxes. Nothing here copies the scan into the repository."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tab_eval.stack import REPO
from tab_scenes.readers import read_scene
from tab_scenes.store import save_scene
from tab_schemas.scene import SceneModel

SHARED_DATA = REPO.parent / "shared" / "data"
SCENE = "scene0050_00"

#: (min (3,), max (3,)) aligned-frame corners of an axis-aligned box.
Box = tuple[np.ndarray, np.ndarray]


def register_in_place(root: Path, shared: Path = SHARED_DATA, scene_id: str = SCENE) -> SceneModel:
    """Register the scan in data root `root` through a `shared/` link to `shared` (its frames are never copied)."""
    (root / "shared").symlink_to(shared)
    scene = read_scene(shared, f"scannet-frames/{scene_id}", scene_id=scene_id)
    frames = [f.model_copy(update={"color": f"shared/{f.color}", "depth": f"shared/{f.depth}"}) for f in scene.frames]
    registered = scene.model_copy(update={"frames": frames, "source": f"shared/{scene.source}"})
    save_scene(root, registered)
    return registered


def gt_boxes(shared: Path = SHARED_DATA, scene_id: str = SCENE) -> dict[int, Box]:
    """Every annotated object's axis-aligned ground-truth box, by object id."""
    objs = json.loads((shared / "scannet-gt" / scene_id / "objects_gt_aabb.json").read_text())["objects"]
    return {int(o["id"]): (np.array(o["min"]), np.array(o["max"])) for o in objs}


__all__ = ["SCENE", "SHARED_DATA", "Box", "gt_boxes", "register_in_place"]
