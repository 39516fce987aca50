"""Tiny analytic scenes written to a data root: a wall at known depth with a box in front, seen by a few cameras."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tab_scenes.store import save_scene
from tab_schemas.scene import FrameRecord, Intrinsics, SceneModel

DEPTH_K = Intrinsics(fx=120.0, fy=120.0, cx=79.5, cy=59.5, width=160, height=120)
COLOR_K = Intrinsics(fx=240.0, fy=240.0, cx=159.5, cy=119.5, width=320, height=240)
WALL_Z = 3.0
BOX_HALF = 0.25
BOX_Z = (1.75, 2.25)


def _camera_pose(x: float) -> np.ndarray:
    """Camera at (x, 0, 0) looking down +z (world = camera axes)."""
    pose = np.eye(4)
    pose[0, 3] = x
    return pose


def render_depth(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) depth (m) of a wall at z = WALL_Z with an axis-aligned box in front, and the box's pixel mask.

    Rays are traced analytically: the box's front face (z = BOX_Z[0], |x|, |y| <= BOX_HALF) occludes the wall.
    """
    u, v = np.meshgrid(np.arange(DEPTH_K.width), np.arange(DEPTH_K.height))
    rx, ry = (u - DEPTH_K.cx) / DEPTH_K.fx, (v - DEPTH_K.cy) / DEPTH_K.fy
    cx = pose[0, 3]
    zf = BOX_Z[0]
    hit = (np.abs(cx + rx * zf) <= BOX_HALF) & (np.abs(ry * zf) <= BOX_HALF)
    return np.where(hit, zf, WALL_Z).astype(np.float32), hit


def write_scene(root: Path, scene_id: str = "analytic", xs: tuple[float, ...] = (-0.3, 0.0, 0.3)) -> SceneModel:
    """Write frames (colour, depth mm, masks of the box at colour resolution) and register the scene."""
    folder = root / "scenes" / scene_id
    folder.mkdir(parents=True, exist_ok=True)
    frames = []
    for i, x in enumerate(xs):
        pose = _camera_pose(x)
        depth, hit = render_depth(pose)
        cv2.imwrite(str(folder / f"{i:05d}.png"), np.rint(depth * 1000).astype(np.uint16))
        cv2.imwrite(str(folder / f"{i:05d}.jpg"), np.full((COLOR_K.height, COLOR_K.width, 3), 128, np.uint8))
        mask = cv2.resize(hit.astype(np.uint8) * 255, (COLOR_K.width, COLOR_K.height), interpolation=cv2.INTER_NEAREST)
        (folder / "masks").mkdir(exist_ok=True)
        cv2.imwrite(str(folder / "masks" / f"{i:05d}.png"), mask)
        frames.append(
            FrameRecord(
                index=i,
                name=f"{i:05d}",
                color=f"scenes/{scene_id}/{i:05d}.jpg",
                depth=f"scenes/{scene_id}/{i:05d}.png",
                pose_c2w=pose.tolist(),
            )
        )
    frames.append(
        FrameRecord(
            index=len(xs), name="bad", color="scenes/x.jpg", depth="scenes/x.png", pose_c2w=None, valid=False,
            invalid_reason="pose_missing",
        )
    )
    scene = SceneModel(
        scene_id=scene_id,
        layout="tab",
        source=f"scenes/{scene_id}",
        depth_scale=1000.0,
        color_intrinsics=COLOR_K,
        depth_intrinsics=DEPTH_K,
        axis_alignment=np.eye(4).tolist(),
        frames=frames,
    )
    save_scene(root, scene)
    return scene
