"""Image-plane boxes (x0, y0, x1, y1) in pixels: the overlap tests the tools use to follow and check an instance."""

from __future__ import annotations

from collections.abc import Sequence


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def box_holds(box: Sequence[float], prompts: Sequence[Sequence[float]]) -> bool:
    """Whether an (x0, y0, x1, y1) box holds at least half of the point prompts (the projected target)."""
    inside = sum(box[0] <= p[0] <= box[2] and box[1] <= p[1] <= box[3] for p in prompts)
    return 2 * inside >= len(prompts)


__all__ = ["box_holds", "box_iou"]
