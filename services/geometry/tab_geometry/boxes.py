"""Boxes of a point cloud in the aligned frame: the benchmarks' AABB and a gravity-aligned (yaw-only) OBB.

Convention: boxes are centre (3,) and size (3,) in metres; corners are (8, 3) with corner i taking the max along axis
k when bit k of i is set (x = bit 0, y = bit 1, z = bit 2), in the box's own axes before rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tab_geometry.camera import check_shape

_SIGNS = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=np.float64) - 0.5  # (8, 3) in +-0.5


@dataclass(frozen=True)
class Box:
    """A box rotated by `yaw` radians about +z (0 for an AABB)."""

    center: np.ndarray
    size: np.ndarray
    yaw: float = 0.0

    def corners(self) -> np.ndarray:
        """(8, 3) corners in the aligned frame."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return (_SIGNS * self.size) @ R.T + self.center


def aabb(points: np.ndarray) -> Box:
    """Min/max axis-aligned box of (N >= 1, 3) `points` (the reference's `calculate_bbox`)."""
    check_shape(points, ("N", 3), "points")
    if len(points) == 0:
        raise ValueError("aabb of an empty cloud")
    lo, hi = points.min(axis=0).astype(np.float64), points.max(axis=0).astype(np.float64)
    return Box(center=(lo + hi) / 2, size=hi - lo)


def gravity_obb(points: np.ndarray) -> Box:
    """Yaw-only oriented box: the minimum-area rectangle of the xy convex hull, extruded over the z range.

    The yaw is folded into [-pi/4, pi/4) so the box's x axis is the one nearest the aligned x axis.
    """
    check_shape(points, ("N", 3), "points")
    if len(points) == 0:
        raise ValueError("obb of an empty cloud")
    z_lo, z_hi = float(points[:, 2].min()), float(points[:, 2].max())
    xy = np.ascontiguousarray(points[:, :2], dtype=np.float32)
    if len(np.unique(xy, axis=0)) < 3:
        box = aabb(points)
        return Box(center=box.center, size=box.size)
    (cx, cy), (w, h), angle_deg = cv2.minAreaRect(xy)
    yaw = float(np.deg2rad(angle_deg))
    while yaw >= np.pi / 4:
        yaw -= np.pi / 2
        w, h = h, w
    while yaw < -np.pi / 4:
        yaw += np.pi / 2
        w, h = h, w
    center = np.array([cx, cy, (z_lo + z_hi) / 2])
    return Box(center=center, size=np.array([w, h, z_hi - z_lo], dtype=np.float64), yaw=yaw)


__all__ = ["Box", "aabb", "gravity_obb"]
