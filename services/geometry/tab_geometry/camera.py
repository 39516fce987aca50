"""Pinhole camera maths: back-projection, projection, rigid transforms and colour/depth registration.

Convention (the team brief, verified on the real scan): a depth pixel (u, v) with depth d metres is the depth-camera
point p_cam = d * K_depth^-1 [u, v, 1]; p_world = pose_c2w @ [p_cam, 1]; p_aligned = axis_alignment @ p_world.
Pixel (u, v): u to the right, v down, integer u at a pixel centre. Depth is the camera z, not the ray length.
A colour pixel is K_color (T_depth->colour p_cam) / z; with no extrinsics the two cameras share a centre, so colour
pixel = K_color K_depth^-1 [u, v, 1] (about 2.025 x depth + (0.76, -1.24) on ScanNet).
"""

from __future__ import annotations

import numpy as np

from tab_schemas.scene import Intrinsics


class ShapeError(ValueError):
    """An array argument has the wrong shape."""


def check_shape(array: np.ndarray, shape: tuple[int | str, ...], name: str) -> None:
    """Raise `ShapeError` unless `array` matches `shape` (ints fixed, strings free)."""
    ok = array.ndim == len(shape) and all(isinstance(s, str) or a == s for a, s in zip(array.shape, shape, strict=True))
    if not ok:
        raise ShapeError(f"{name}: expected shape {shape}, got {array.shape}")


def intrinsics_matrix(intr: Intrinsics) -> np.ndarray:
    """(3, 3) float64 pinhole matrix K of `intr`."""
    return np.array([[intr.fx, 0.0, intr.cx], [0.0, intr.fy, intr.cy], [0.0, 0.0, 1.0]])


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float32 rays K^-1 [u, v, 1] (z = 1) for every pixel centre of a width x height image."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.stack([x, y, np.ones_like(x)], axis=-1).astype(np.float32)


def backproject_depth(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points of the pixels of `depth_m` that are valid (> 0) and in `mask`.

    Args:
        depth_m: (H, W) depth in metres, 0 = no reading.
        K: (3, 3) intrinsics of the depth image.
        mask: optional (H, W) bool selection.
    Returns:
        (N, 3) float32 points in the camera frame, row-major pixel order.

    Example:
        >>> K = np.array([[500.0, 0, 2], [0, 500.0, 1], [0, 0, 1]])
        >>> backproject_depth(np.full((3, 5), 2.0, np.float32), K)[7].tolist()  # pixel (u=2, v=1): the axis
        [0.0, 0.0, 2.0]
    """
    check_shape(depth_m, ("H", "W"), "depth_m")
    sel = depth_m > 0
    if mask is not None:
        check_shape(mask, depth_m.shape, "mask")
        sel &= mask
    v, u = np.nonzero(sel)
    d = depth_m[v, u].astype(np.float32)
    x = (u - K[0, 2]) / K[0, 0] * d
    y = (v - K[1, 2]) / K[1, 1] * d
    return np.stack([x, y, d], axis=-1).astype(np.float32)


def project_points(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels and depths of camera-frame points: u = fx X/Z + cx, v = fy Y/Z + cy.

    Args:
        points_cam: (N, 3) camera-frame points, metres.
        K: (3, 3) intrinsics.
    Returns:
        (N, 2) float64 pixels (nan where Z <= 0) and (N,) float64 depths Z.

    Example:
        >>> K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
        >>> project_points(np.array([[0.0, 0.0, 2.0]]), K)[0].tolist()
        [[320.0, 240.0]]
    """
    check_shape(points_cam, ("N", 3), "points_cam")
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(z > 0, 1.0 / z, np.nan)
    uv = np.stack([K[0, 0] * p[:, 0] * inv + K[0, 2], K[1, 1] * p[:, 1] * inv + K[1, 2]], axis=-1)
    return uv, z


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by the (4, 4) homogeneous transform T: T @ [p, 1]."""
    check_shape(T, (4, 4), "T")
    check_shape(points, ("N", 3), "points")
    T = np.asarray(T, dtype=np.float64)
    return (np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]).astype(points.dtype, copy=False)


def depth_to_color_transform(color_to_depth: np.ndarray | None) -> np.ndarray:
    """(4, 4) depth-camera to colour-camera transform; identity where the scene gives no extrinsics."""
    return np.eye(4) if color_to_depth is None else np.linalg.inv(np.asarray(color_to_depth, dtype=np.float64))


def registered_color_pixels(K_depth: np.ndarray, K_color: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 2) float64 colour pixel of every depth pixel when the cameras share a centre: K_color K_depth^-1 [u,v,1].

    Valid only with identity extrinsics (then the mapping does not depend on depth), which is ScanNet's case.
    """
    M = K_color @ np.linalg.inv(K_depth)
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([M[0, 0] * u + M[0, 1] * v + M[0, 2], M[1, 0] * u + M[1, 1] * v + M[1, 2]], axis=-1)


def round_pixels_in_image(uv: np.ndarray, width: int, height: int, border: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Rounded integer pixels of (N, 2) `uv` and an (N,) bool flag: inside the image by at least `border` pixels."""
    with np.errstate(invalid="ignore"):
        r = np.rint(np.nan_to_num(uv, nan=-1e9, posinf=-1e9, neginf=-1e9))
    inside = (
        (r[:, 0] >= border) & (r[:, 0] <= width - 1 - border) & (r[:, 1] >= border) & (r[:, 1] <= height - 1 - border)
    )
    r = np.clip(r, -1e6, 1e6).astype(np.int64)
    return r, inside


__all__ = [
    "ShapeError",
    "backproject_depth",
    "check_shape",
    "depth_to_color_transform",
    "intrinsics_matrix",
    "pixel_rays",
    "project_points",
    "registered_color_pixels",
    "round_pixels_in_image",
    "transform_points",
]
