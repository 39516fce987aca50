"""The project's one box IoU of each kind: axis-aligned 3D boxes (centre+size `[cx, cy, cz, dx, dy, dz]`, aligned
frame, metres) and image boxes (`[x1, y1, x2, y2]`, pixels).

Here, beside the scene readers, so that services (proposal snapping, the vision service's de-duplication, the
agent's track association), the simulators and the benchmark rules (`tab_eval.metrics`) share them without a
service depending on the evaluation package.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def as_boxes(boxes: ArrayLike) -> FloatArray:
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.shape[-1] != 6:
        raise ValueError(f"boxes must have a last axis of 6 (cx,cy,cz,dx,dy,dz), got shape {arr.shape}")
    return arr


def iou_3d_many(pred: ArrayLike, boxes: ArrayLike) -> FloatArray:
    """IoU of one centre+size box against each of `boxes` (N, 6); 0 where the union is empty."""
    p = as_boxes(pred)
    g = as_boxes(boxes).reshape(-1, 6)
    p_lo, p_hi = p[:3] - p[3:] / 2, p[:3] + p[3:] / 2
    g_lo, g_hi = g[:, :3] - g[:, 3:] / 2, g[:, :3] + g[:, 3:] / 2
    inter = np.prod(np.clip(np.minimum(p_hi, g_hi) - np.maximum(p_lo, g_lo), 0.0, None), axis=1)
    union = np.prod(p[3:]) + np.prod(g[:, 3:], axis=1) - inter
    out = np.zeros(len(g), dtype=np.float64)
    np.divide(inter, union, out=out, where=union > 0)
    return out


def iou_xyxy_matrix(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """(N, M) IoU of (N, 4) and (M, 4) xyxy image boxes; 0 where the union is empty (an inverted box has area 0)."""
    p = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    g = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    w = np.clip(np.minimum(p[:, None, 2], g[None, :, 2]) - np.maximum(p[:, None, 0], g[None, :, 0]), 0.0, None)
    h = np.clip(np.minimum(p[:, None, 3], g[None, :, 3]) - np.maximum(p[:, None, 1], g[None, :, 1]), 0.0, None)
    inter = w * h
    area_p = (p[:, 2] - p[:, 0]).clip(0) * (p[:, 3] - p[:, 1]).clip(0)
    area_g = (g[:, 2] - g[:, 0]).clip(0) * (g[:, 3] - g[:, 1]).clip(0)
    union = area_p[:, None] + area_g[None, :] - inter
    out: FloatArray = np.zeros(inter.shape, dtype=np.float64)
    np.divide(inter, union, out=out, where=union > 0)
    return out


def iou_xyxy(a: ArrayLike, b: ArrayLike) -> float:
    """IoU of two xyxy image boxes.

    >>> iou_xyxy([0, 0, 2, 2], [1, 0, 3, 2])
    0.3333333333333333
    """
    return float(iou_xyxy_matrix(a, b)[0, 0])


__all__ = ["as_boxes", "iou_3d_many", "iou_xyxy", "iou_xyxy_matrix"]
