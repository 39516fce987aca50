"""Per-scene camera constants, computed once per scene and reused by every frame of every request.

Convention: see `tab_geometry.camera`. Frame poses are camera-to-world in the raw world frame; `aligned_c2w` folds
the axis alignment in, so aligned points are `aligned_c2w(i) @ [p_cam, 1]`. Most scans share one intrinsics pair;
manifest scans may give a frame its own, so cameras are looked up per frame and shared between equal pairs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tab_geometry.camera import (
    depth_to_color_transform,
    intrinsics_matrix,
    pixel_rays,
    registered_color_pixels,
)
from tab_schemas.scene import Intrinsics, SceneModel


@dataclass(frozen=True)
class CameraPair:
    """The depth and colour cameras of a frame.

    Attributes:
        K_depth, K_color: (3, 3) intrinsics at depth and colour resolution.
        depth_size, color_size: (width, height) of each stream.
        depth_to_color: (4, 4) depth-camera to colour-camera transform.
        registered: True when the extrinsics are identity, so `color_index` is valid for every depth.
        rays: (H, W, 3) float32 depth-camera rays with z = 1.
        color_u, color_v: (W,) and (H,) int64 rounded colour column of each depth column and colour row of each
            depth row (-1 outside the colour image). With zero-skew intrinsics and identity extrinsics the colour pixel
            of depth pixel (u, v) is (color_u[u], color_v[v]). Only meaningful when `registered`.
    """

    K_depth: np.ndarray
    K_color: np.ndarray
    depth_size: tuple[int, int]
    color_size: tuple[int, int]
    depth_to_color: np.ndarray
    registered: bool
    rays: np.ndarray = field(repr=False)
    color_u: np.ndarray = field(repr=False)
    color_v: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class SceneGeometry:
    """Camera constants and poses of one registered scene (frames without a pose are absent)."""

    axis_alignment: np.ndarray
    cameras: dict[int, CameraPair] = field(repr=False)
    poses_c2w: dict[int, np.ndarray] = field(repr=False)

    def camera(self, frame: int) -> CameraPair:
        return self.cameras[frame]

    def aligned_c2w(self, frame: int) -> np.ndarray:
        """(4, 4) depth camera to aligned frame of `frame` (axis_alignment @ pose_c2w)."""
        return self.axis_alignment @ self.poses_c2w[frame]

    def aligned_w2c(self, frame: int) -> np.ndarray:
        """(4, 4) aligned frame to depth camera of `frame`."""
        return np.linalg.inv(self.aligned_c2w(frame))


def build_camera_pair(depth: Intrinsics, color: Intrinsics, color_to_depth: np.ndarray | None) -> CameraPair:
    """Constants of one depth/colour camera pair."""
    K_d, K_c = intrinsics_matrix(depth), intrinsics_matrix(color)
    d2c = depth_to_color_transform(color_to_depth)
    uv = registered_color_pixels(K_d, K_c, depth.width, depth.height)
    cu, cv = np.rint(uv[0, :, 0]).astype(np.int64), np.rint(uv[:, 0, 1]).astype(np.int64)
    return CameraPair(
        K_depth=K_d,
        K_color=K_c,
        depth_size=(depth.width, depth.height),
        color_size=(color.width, color.height),
        depth_to_color=d2c,
        registered=bool(np.allclose(d2c, np.eye(4), atol=1e-9)),
        rays=pixel_rays(K_d, depth.width, depth.height),
        color_u=np.where((cu >= 0) & (cu < color.width), cu, -1),
        color_v=np.where((cv >= 0) & (cv < color.height), cv, -1),
    )


def build_scene_geometry(scene: SceneModel) -> SceneGeometry:
    """Camera constants of `scene`, one `CameraPair` per distinct intrinsics pair."""
    c2d = None if scene.color_to_depth is None else np.asarray(scene.color_to_depth, dtype=np.float64)
    pairs: dict[str, CameraPair] = {}
    cameras: dict[int, CameraPair] = {}
    for f in scene.frames:
        depth = f.depth_intrinsics or scene.depth_intrinsics
        color = f.color_intrinsics or scene.color_intrinsics
        key = depth.model_dump_json() + color.model_dump_json()
        if key not in pairs:
            pairs[key] = build_camera_pair(depth, color, c2d)
        cameras[f.index] = pairs[key]
    poses = {f.index: np.asarray(f.pose_c2w, dtype=np.float64) for f in scene.frames if f.pose_c2w is not None}
    return SceneGeometry(
        axis_alignment=np.asarray(scene.axis_alignment, dtype=np.float64), cameras=cameras, poses_c2w=poses
    )


__all__ = ["CameraPair", "SceneGeometry", "build_camera_pair", "build_scene_geometry"]
