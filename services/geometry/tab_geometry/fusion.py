"""Masked back-projection of one RGB-D frame into the aligned frame, and the fusion of many frames.

Convention: see `tab_geometry.camera`. Masks are at colour resolution and are sampled at the rounded registered
colour pixel of each depth pixel (the reference's lookup); depth pixels whose colour pixel falls outside the colour
image are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tab_geometry.camera import check_shape, project_points, round_pixels_in_image, transform_points
from tab_geometry.scene_geometry import CameraPair


@dataclass(frozen=True)
class FrameFilter:
    """Robustness options applied per frame before fusion (see `ReconstructOptions`)."""

    erode_px: int = 0
    drop_depth_edges: bool = False
    depth_edge_m: float = 0.05
    depth_edge_rel: float = 0.0
    edge_band_px: int = 1
    edge_side: str = "both"
    max_depth_m: float | None = None
    contact_erode_px: int = 0


def erode_mask(mask: np.ndarray, radius_px: int) -> np.ndarray:
    """(H, W) bool mask eroded by a disc of `radius_px` pixels (0: unchanged); trims segmenter boundary spill."""
    if radius_px <= 0:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))
    return cv2.erode(mask.astype(np.uint8), kernel).astype(bool)


def depth_edges(depth_m: np.ndarray, jump_m: float, rel: float = 0.0, band_px: int = 1) -> np.ndarray:
    """(H, W) bool: pixels within `band_px` of a depth discontinuity, on both sides.

    A discontinuity is a 4-neighbour pair, both valid, whose depths differ by more than `jump_m + rel * d` (d the
    nearer depth). Both sides go: mask spill lands across the contour and flying pixels sit between the surfaces
    (dropping only the far side measured 0.65 instead of 0.74 mean IoU on the real scan's spilled masks). Pixels next
    to missing depth are not edges: holes are common on glass and dark surfaces.
    """
    check_shape(depth_m, ("H", "W"), "depth_m")
    d = depth_m
    edge = np.zeros(d.shape, dtype=bool)
    for a, b, sa, sb in (
        (d[:, 1:], d[:, :-1], (slice(None), slice(1, None)), (slice(None), slice(None, -1))),
        (d[1:, :], d[:-1, :], (slice(1, None), slice(None)), (slice(None, -1), slice(None))),
    ):
        near = np.minimum(a, b)
        jump = (np.abs(a - b) > jump_m + rel * near) & (near > 0)
        edge[sa] |= jump
        edge[sb] |= jump
    if band_px > 1:
        kernel = np.ones((2 * band_px - 1, 2 * band_px - 1), np.uint8)
        edge = cv2.dilate(edge.astype(np.uint8), kernel).astype(bool)
    return edge


def far_side_edges(depth_m: np.ndarray, jump_m: float, rel: float = 0.0, band_px: int = 1) -> np.ndarray:
    """(H, W) bool: pixels more than `jump_m + rel * d` behind a valid pixel within `band_px` (a square window).

    Only the far side of a discontinuity: a correct mask's contour pixels there are the occluding object, while
    spill, misregistration and flying pixels land behind it; thin parts in front (legs, stems) stay whole.
    """
    check_shape(depth_m, ("H", "W"), "depth_m")
    d = np.where(depth_m > 0, depth_m, np.inf).astype(np.float32)
    nearest = cv2.erode(d, np.ones((2 * band_px + 1, 2 * band_px + 1), np.uint8))
    return (depth_m > 0) & (depth_m - nearest > jump_m + rel * depth_m)


def masked_frame_points(
    depth_m: np.ndarray,
    mask: np.ndarray,
    camera: CameraPair,
    aligned_c2w: np.ndarray,
    filt: FrameFilter,
) -> np.ndarray:
    """Aligned-frame points of the depth pixels whose registered colour pixel lies in `mask` (eroded by the filter).

    Args:
        depth_m: (H_d, W_d) depth in metres, 0 = no reading.
        mask: (H_c, W_c) bool target mask at colour resolution.
        camera: the frame's depth and colour cameras.
        aligned_c2w: (4, 4) depth camera to aligned frame.
        filt: per-frame robustness options (erosion, max depth, depth-edge trimming).
    Returns:
        (N, 3) float32 points in the aligned frame, metres.
    With registered cameras only the mask's bounding box is processed (a target covers a few % of a frame).
    """
    w_d, h_d = camera.depth_size
    w_c, h_c = camera.color_size
    check_shape(depth_m, (h_d, w_d), "depth_m")
    check_shape(mask, (h_c, w_c), "mask")
    if camera.registered:
        v, u = _registered_hits(depth_m, mask, camera, filt)
        pts = camera.rays[v, u] * depth_m[v, u][:, None]
    else:
        valid = _valid_depth(depth_m, filt)
        v, u = np.nonzero(valid)
        pts = camera.rays[v, u] * depth_m[v, u][:, None]
        uv, z = project_points(transform_points(camera.depth_to_color, pts), camera.K_color)
        r, inside = round_pixels_in_image(uv, w_c, h_c)
        inside &= z > 0
        keep = np.zeros(len(pts), dtype=bool)
        keep[inside] = erode_mask(mask, filt.erode_px)[r[inside, 1], r[inside, 0]]
        pts = pts[keep]
    T = aligned_c2w.astype(np.float32)
    return pts @ T[:3, :3].T + T[:3, 3]


def _valid_depth(depth_m: np.ndarray, filt: FrameFilter) -> np.ndarray:
    """(H, W) bool: a reading, within the maximum depth, and off depth edges (as the filter asks)."""
    valid = depth_m > 0
    if filt.max_depth_m is not None:
        valid &= depth_m <= filt.max_depth_m
    if filt.drop_depth_edges:
        edges = far_side_edges if filt.edge_side == "far" else depth_edges
        valid &= ~edges(depth_m, filt.depth_edge_m, filt.depth_edge_rel, filt.edge_band_px)
    return valid


def _registered_hits(
    depth_m: np.ndarray, mask: np.ndarray, camera: CameraPair, filt: FrameFilter
) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the valid depth pixels whose colour pixel (color_v[v], color_u[u]) is in the eroded mask."""
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if w == 0 or h == 0:
        return empty
    r = filt.erode_px
    x0, y0 = max(x - r - 1, 0), max(y - r - 1, 0)
    crop = erode_mask(mask[y0 : y + h + r + 1, x0 : x + w + r + 1], r)
    cu, cv = camera.color_u, camera.color_v
    cols = np.nonzero((cu >= x) & (cu < x + w))[0]
    rows = np.nonzero((cv >= y) & (cv < y + h))[0]
    if len(cols) == 0 or len(rows) == 0:
        return empty
    c0, c1, r0, r1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
    pad = filt.edge_band_px + 1 if filt.drop_depth_edges else 0
    p0, q0 = max(r0 - pad, 0), max(c0 - pad, 0)
    valid = _valid_depth(depth_m[p0 : r1 + pad, q0 : c1 + pad], filt)[r0 - p0 : r1 - p0, c0 - q0 : c1 - q0]
    hit = crop[cv[r0:r1, None] - y0, cu[None, c0:c1] - x0]
    if filt.contact_erode_px > 0:
        k = filt.contact_erode_px
        a0, b0 = max(r0 - 1, 0), max(c0 - 1, 0)
        d = depth_m[a0 : r1 + 1, b0 : c1 + 1]
        m = np.zeros(d.shape, dtype=bool)
        m[r0 - a0 : r0 - a0 + hit.shape[0], c0 - b0 : c0 - b0 + hit.shape[1]] = hit
        hit = hit & ~contact_band(d, m, filt.depth_edge_m, filt.depth_edge_rel, k)[
            r0 - a0 : r0 - a0 + hit.shape[0], c0 - b0 : c0 - b0 + hit.shape[1]
        ]
    v, u = np.nonzero(valid & hit)
    return v + r0, u + c0


def contact_band(depth_m: np.ndarray, mask: np.ndarray, jump_m: float, rel: float, band_px: int) -> np.ndarray:
    """(H, W) bool: mask pixels within `band_px` of a contour pixel whose outside neighbour continues its surface.

    Where a mask's contour has no depth jump the mask has run onto a surface the object touches (a bed under a pillow,
    the floor under a box): that is where a segmenter's spill lands. Contours at depth jumps (an object in front of a
    far background, thin legs and stems) are left alone; the far-side trim handles them.
    """
    inside = mask & (depth_m > 0)
    cont = np.zeros(mask.shape, dtype=bool)
    h, w = mask.shape
    for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        src = (slice(max(dv, 0), h + min(dv, 0)), slice(max(du, 0), w + min(du, 0)))
        dst = (slice(max(-dv, 0), h + min(-dv, 0)), slice(max(-du, 0), w + min(-du, 0)))
        d_in, d_out = depth_m[dst], depth_m[src]
        near = np.minimum(d_in, d_out)
        cont[dst] |= inside[dst] & ~mask[src] & (d_out > 0) & (np.abs(d_in - d_out) <= jump_m + rel * near)
    if not cont.any():
        return cont
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band_px - 1, 2 * band_px - 1))
    return cv2.dilate(cont.view(np.uint8), kernel).astype(bool) & mask


def fuse(clouds: list[np.ndarray]) -> np.ndarray:
    """(sum N_i, 3) float32 concatenation of per-frame clouds (an empty (0, 3) array when there are none)."""
    if not clouds:
        return np.zeros((0, 3), dtype=np.float32)
    return np.concatenate(clouds, axis=0).astype(np.float32, copy=False)


__all__ = ["FrameFilter", "contact_band", "depth_edges", "erode_mask", "far_side_edges", "fuse", "masked_frame_points"]
