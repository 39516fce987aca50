"""Image-plane boxes (x0, y0, x1, y1) in pixels: the prompt test the tools use to check an instance (their IoU is
the project's one, `tab_scenes.boxes.iou_xyxy`)."""

from __future__ import annotations

from collections.abc import Sequence


def box_holds(box: Sequence[float], prompts: Sequence[Sequence[float]]) -> bool:
    """Whether an (x0, y0, x1, y1) box holds at least half of the point prompts (the projected target)."""
    inside = sum(box[0] <= p[0] <= box[2] and box[1] <= p[1] <= box[3] for p in prompts)
    return 2 * inside >= len(prompts)


__all__ = ["box_holds"]
