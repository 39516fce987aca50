"""De-duplication of overlapping instances (greedy NMS by mask or box IoU); the reference code did none.

Box IoU is `tab_scenes.boxes.iou_xyxy_matrix`, the project's one.

Pure numpy; IoU of masks is computed on a strided copy (long side <= `max_side` px), which changes IoU by a
fraction of a percent on object-sized masks and keeps the cost independent of the image resolution.
"""

from __future__ import annotations

import numpy as np


def mask_iou_matrix(masks: np.ndarray, max_side: int = 256) -> np.ndarray:
    """(K, K) IoU of (K, H, W) bool masks."""
    k, h, w = masks.shape
    step = max(1, int(np.ceil(max(h, w) / max_side)))
    flat = masks[:, ::step, ::step].reshape(k, -1).astype(np.float32)
    inter = flat @ flat.T
    area = flat.sum(axis=1)
    union = area[:, None] + area[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def greedy_nms(iou: np.ndarray, scores: np.ndarray, iou_threshold: float) -> list[int]:
    """Indices kept, best score first: each drops every later one overlapping it with IoU > threshold."""
    order = np.argsort(-scores, kind="stable")
    suppressed = np.zeros(len(scores), dtype=bool)
    keep: list[int] = []
    for i in order:
        if suppressed[i]:
            continue
        keep.append(int(i))
        suppressed |= iou[i] > iou_threshold
    return keep


__all__ = ["greedy_nms", "mask_iou_matrix"]
