"""A hand-made scene of rectangles with exact instance masks, for vision tests and the benchmark.

Layout as tab_sim writes it (colour JPEGs, gt/objects.json, gt/instances/NNNNN.png uint16 with id + 1), small
enough that a test knows every pixel: frame i uses LAYOUT[i % 3], in 320x240 units scaled to the chosen size.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tab_scenes.store import save_scene
from tab_schemas.groundtruth import GroundTruth, GTObject
from tab_schemas.scene import FrameRecord, Intrinsics, SceneModel

MINI_ID = "mini0000_00"
W, H = 320, 240
EYE = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]

OBJECTS = [
    GTObject(id=0, label="chair", center=[0, 0, 0], size=[1, 1, 1], attributes={"color": "red"}),
    GTObject(id=1, label="chair", center=[1, 0, 0], size=[1, 1, 1], attributes={"color": "blue"}),
    GTObject(id=2, label="table", center=[2, 0, 0], size=[1, 1, 1]),
    GTObject(id=3, label="trash can", center=[3, 0, 0], size=[1, 1, 1]),
    GTObject(id=4, label="wall", center=[0, 5, 0], size=[9, 0.1, 3], structural=True),
]
# per frame: object id -> (x1, y1, x2, y2) rectangle; later entries paint over earlier ones
LAYOUT: list[dict[int, tuple[int, int, int, int]]] = [
    {4: (0, 0, 320, 60), 0: (20, 100, 80, 200), 1: (100, 100, 160, 200), 2: (160, 120, 260, 200)},
    {4: (0, 0, 320, 60), 0: (200, 80, 280, 220), 3: (20, 150, 60, 230)},
    {4: (0, 0, 320, 60), 2: (40, 100, 300, 200)},
]
COLOURS = {0: (200, 30, 30), 1: (30, 30, 200), 2: (120, 80, 40), 3: (60, 60, 60), 4: (220, 220, 210)}


def instance_map(frame: int, scale: int = 1) -> np.ndarray:
    """(H, W) uint16 ground truth of `frame` (object id + 1, 0 = nothing) at `scale` x 320x240."""
    inst = np.zeros((H * scale, W * scale), np.uint16)
    for oid, (x1, y1, x2, y2) in LAYOUT[frame % len(LAYOUT)].items():
        inst[y1 * scale : y2 * scale, x1 * scale : x2 * scale] = oid + 1
    return inst


def build_mini_scene(data_root: Path, scene_id: str = MINI_ID, frames: int = 3, scale: int = 1) -> SceneModel:
    """Write the scene under `data_root/scenes/<scene_id>` and register it."""
    folder = data_root / "scenes" / scene_id
    (folder / "gt" / "instances").mkdir(parents=True, exist_ok=True)
    records = []
    for i in range(frames):
        name = f"{i:05d}"
        inst = instance_map(i, scale)
        rgb = np.full((*inst.shape, 3), 90, np.uint8)
        for oid, colour in COLOURS.items():
            rgb[inst == oid + 1] = colour
        cv2.imwrite(str(folder / f"{name}.jpg"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / f"{name}.png"), np.full((H // 2, W // 2), 1500, np.uint16))
        cv2.imwrite(str(folder / "gt" / "instances" / f"{name}.png"), inst)
        records.append(FrameRecord(index=i, name=name, color=f"scenes/{scene_id}/{name}.jpg",
                                   depth=f"scenes/{scene_id}/{name}.png", pose_c2w=EYE))
    (folder / "gt" / "objects.json").write_text(GroundTruth(scene_id=scene_id, objects=OBJECTS).model_dump_json())
    f = 300.0 * scale
    scene = SceneModel(
        scene_id=scene_id, layout="tab", source=f"scenes/{scene_id}", depth_scale=1000.0,
        color_intrinsics=Intrinsics(fx=f, fy=f, cx=W * scale / 2, cy=H * scale / 2, width=W * scale,
                                    height=H * scale),
        depth_intrinsics=Intrinsics(fx=150, fy=150, cx=80, cy=60, width=W // 2, height=H // 2),
        axis_alignment=EYE, frames=records, ground_truth=f"scenes/{scene_id}/gt",
    )
    save_scene(data_root, scene)
    return scene


__all__ = ["LAYOUT", "MINI_ID", "OBJECTS", "H", "W", "build_mini_scene", "instance_map"]
