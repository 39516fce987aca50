"""Multi-view mask consistency (visual-hull style voting) of a fused target cloud.

A fused point is kept when, in the other masked frames that observe its location, it lands inside their masks: a
boundary spill, a flying pixel or a misregistered background pixel is masked in one view but falls outside the
object's silhouette (or in front of the observed surface) in the others, while thin parts stay consistent in every
view. So spill is removed without eroding masks, which cut chair legs and plant stems.

The same vote also *confirms* points: one that every observing view agrees with, and that several views see on their
observed surface, is real geometry of the target even where it is sparse, so outlier removal may spare it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tab_geometry.camera import check_shape
from tab_geometry.scene_geometry import CameraPair


@dataclass(frozen=True)
class MaskView:
    """One masked frame as seen by the vote: colour-resolution mask, depth (m), cameras, aligned -> depth camera."""

    mask: np.ndarray
    depth_m: np.ndarray
    camera: CameraPair
    w2c: np.ndarray


@dataclass(frozen=True)
class ConsistencyParams:
    """Vote parameters (see `ReconstructOptions.consistency_*`)."""

    min_fraction: float = 0.7
    occlusion_m: float = 0.05
    free_space_m: float = 0.02
    confirm_views: int | None = None


@dataclass(frozen=True)
class Votes:
    """Per point: views observing it, views agreeing, and agreeing views whose surface it lies on (+-free_space_m)."""

    seen: np.ndarray
    agree: np.ndarray
    on_surface: np.ndarray


def consistency_votes(points: np.ndarray, views: list[MaskView], params: ConsistencyParams) -> Votes:
    """(N,) int32 counts of views observing each aligned point, of those agreeing, and of those seeing it on surface.

    A view observes a point when it projects into the image onto a depth reading and is not more than `occlusion_m`
    behind it (occluded points say nothing). It agrees when the point's colour pixel is in the mask and the point is
    not more than `free_space_m` in front of the observed surface (the view sees through it).
    """
    check_shape(points, ("N", 3), "points")
    pts = np.asarray(points, dtype=np.float32)
    seen = np.zeros(len(pts), np.int32)
    agree = np.zeros(len(pts), np.int32)
    on_surface = np.zeros(len(pts), np.int32)
    for view in views:
        T = view.w2c.astype(np.float32)
        p = pts @ T[:3, :3].T + T[:3, 3]
        z = p[:, 2]
        front = z > 1e-3
        inv = np.where(front, 1.0 / np.where(front, z, 1.0), 0.0)
        x, y = p[:, 0] * inv, p[:, 1] * inv
        cam = view.camera
        ud = np.rint(cam.K_depth[0, 0] * x + cam.K_depth[0, 2]).astype(np.int64)
        vd = np.rint(cam.K_depth[1, 1] * y + cam.K_depth[1, 2]).astype(np.int64)
        w_d, h_d = cam.depth_size
        ok = front & (ud >= 0) & (ud < w_d) & (vd >= 0) & (vd < h_d)
        d = np.zeros(len(p), np.float32)
        d[ok] = view.depth_m[vd[ok], ud[ok]]
        ok &= (d > 0) & (z <= d + params.occlusion_m)
        uc = np.rint(cam.K_color[0, 0] * x + cam.K_color[0, 2]).astype(np.int64)
        vc = np.rint(cam.K_color[1, 1] * y + cam.K_color[1, 2]).astype(np.int64)
        w_c, h_c = cam.color_size
        okc = ok & (uc >= 0) & (uc < w_c) & (vc >= 0) & (vc < h_c) & (z >= d - params.free_space_m)
        hit = np.zeros(len(p), dtype=bool)
        hit[okc] = view.mask[vc[okc], uc[okc]]
        seen += ok
        agree += hit
        on_surface += hit & (z <= d + params.free_space_m)
    return Votes(seen, agree, on_surface)


def consistent_points(
    points: np.ndarray, views: list[MaskView], params: ConsistencyParams
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bool each: points to keep and confirmed points.

    Kept: agreed with by at least `min_fraction` of the views observing them (unobserved ones stay). Confirmed: kept,
    agreed with by every observing view, and seen on the surface by at least `confirm_views` of them (None: none).
    Registered cameras only (colour pixel = K_color p / z); with one view there is nothing to compare: all stay,
    none is confirmed.
    """
    if len(views) < 2 or len(points) == 0:
        return np.ones(len(points), dtype=bool), np.zeros(len(points), dtype=bool)
    votes = consistency_votes(points, views, params)
    keep = (votes.seen == 0) | (votes.agree >= params.min_fraction * votes.seen)
    if params.confirm_views is None:
        return keep, np.zeros(len(points), dtype=bool)
    confirmed = (votes.agree == votes.seen) & (votes.on_surface >= params.confirm_views)
    return keep, confirmed


__all__ = ["ConsistencyParams", "MaskView", "Votes", "consistency_votes", "consistent_points"]
