"""Every picture the system draws: the Set-of-Marks image (numbered boxes the VLM picks an id from), the chosen
target's box, and the job's box views (a 3D box's projected edges in a few frames, tiled).

Follows the reference's look (red boxes, white digits with a black stroke on an orange patch at the box
centre) with sizes scaled to the image, so ids stay legible once the VLM client resizes to ~1280 px. The font
is Pillow's bundled scalable one (`ImageFont.load_default(size=...)`): no system font is assumed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont

BOX_RGB = (255, 0, 0)
PATCH_RGB = (255, 140, 0)
TEXT_RGB = (255, 255, 255)
STROKE_RGB = (0, 0, 0)
MASK_ALPHA = 0.35


@dataclass(frozen=True)
class MarkSpec:
    """One instance to draw: its id, xyxy box in pixels and optional (H, W) bool mask."""

    id: int
    box_xyxy: tuple[float, float, float, float]
    mask: np.ndarray | None = None


@lru_cache(maxsize=8)
def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def render_marks(image: np.ndarray, marks: Sequence[MarkSpec], style: str = "marks") -> Image.Image:
    """RGB image with each mark's box (and tinted mask); style 'marks' adds the id patch, 'target' does not.

    image: (H, W, 3) uint8 RGB. Sizes scale with the width: 5 px lines and 40 px digits at 1296 px, as the
    reference draws them.
    """
    h, w = image.shape[:2]
    canvas = image.astype(np.float32)
    for m in marks:
        if m.mask is not None and m.mask.shape == (h, w):
            canvas[m.mask] = (1 - MASK_ALPHA) * canvas[m.mask] + MASK_ALPHA * np.array(BOX_RGB, np.float32)
    out = Image.fromarray(canvas.clip(0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(out)
    scale = w / 1296
    line = max(2, round(5 * scale))
    font = _font(max(14, round(40 * scale)))
    stroke = max(1, round(2 * scale))
    for m in marks:
        x1, y1, x2, y2 = m.box_xyxy
        draw.rectangle([x1, y1, max(x1, x2 - 1), max(y1, y2 - 1)], outline=BOX_RGB, width=line)
    if style == "marks":
        for m in marks:
            x1, y1, x2, y2 = m.box_xyxy
            cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
            text = str(m.id)
            left, top, right, bottom = draw.textbbox((cx, cy), text, font=font, anchor="mm", stroke_width=stroke)
            pad = max(3, round(6 * scale))
            draw.rectangle([left - pad, top - pad, right + pad, bottom + pad], fill=PATCH_RGB)
            draw.text((cx, cy), text, font=font, fill=TEXT_RGB, anchor="mm", stroke_width=stroke,
                      stroke_fill=STROKE_RGB)
    return out


#: One tile of the box-views sheet (half the ScanNet colour size), its edge colour, width and label colour.
TILE = (648, 484)
EDGE_RGB = (0, 255, 0)
EDGE_WIDTH = 5
LABEL_RGB = (255, 255, 0)
#: Pixel coordinates are clipped to this magnitude before drawing (a hostile 1e300 must not reach the rasteriser).
MAX_COORD = 32768.0


@dataclass(frozen=True)
class BoxViewSpec:
    """One frame of the box views: its image, the 8 projected corners and their camera depths."""

    frame: int
    image: np.ndarray
    pixels: Sequence[Sequence[float]]
    depths: Sequence[float]


def render_box_views(views: Sequence[BoxViewSpec], edges: Sequence[tuple[int, int]]) -> Image.Image:
    """A sheet of `TILE`-sized tiles, two per row: each frame with the box edges whose both corners lie in front
    of the camera, drawn at the frame's own resolution, and its frame number."""
    sheet = Image.new("RGB", (TILE[0] * 2, TILE[1] * ((len(views) + 1) // 2)))
    for k, view in enumerate(views):
        img = Image.fromarray(view.image)
        draw = ImageDraw.Draw(img)
        corners = np.clip(np.asarray(view.pixels, dtype=np.float64), -MAX_COORD, MAX_COORD)
        for i, j in edges:
            if view.depths[i] > 0 and view.depths[j] > 0:
                draw.line([tuple(corners[i]), tuple(corners[j])], fill=EDGE_RGB, width=EDGE_WIDTH)
        draw.text((12, 12), f"frame {view.frame}", fill=LABEL_RGB)
        sheet.paste(img.resize(TILE), ((k % 2) * TILE[0], (k // 2) * TILE[1]))
    return sheet


__all__ = ["BOX_RGB", "PATCH_RGB", "TILE", "BoxViewSpec", "MarkSpec", "render_box_views", "render_marks"]
