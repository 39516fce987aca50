"""Furniture built from primitive parts, with per-instance sizes and named colours.

Each builder returns parts in the object's local frame: origin at the centre of its floor footprint, x to
its right, y to its back, z up (so its front faces -y). Parts are boxes, cylinders (axis z) or ellipsoids,
each given by its centre and its axis-aligned extent.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

RGB = tuple[float, float, float]

COLORS: dict[str, RGB] = {
    "red": (0.72, 0.14, 0.13),
    "blue": (0.16, 0.30, 0.72),
    "green": (0.20, 0.55, 0.24),
    "yellow": (0.90, 0.78, 0.20),
    "white": (0.90, 0.90, 0.88),
    "black": (0.07, 0.07, 0.08),
    "gray": (0.50, 0.50, 0.50),
    "brown": (0.45, 0.28, 0.15),
    "beige": (0.84, 0.76, 0.60),
    "orange": (0.90, 0.48, 0.14),
    "purple": (0.48, 0.24, 0.58),
    "pink": (0.90, 0.55, 0.65),
}
DARK_COLORS = frozenset({"black", "brown"})

PartKind = Literal["box", "cylinder", "ellipsoid"]


@dataclass
class Part:
    kind: PartKind
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    color: RGB
    glossy: bool = False


@dataclass
class Built:
    """An object's parts plus its footprint (w, d), height, size word and the height of a surface on top."""

    parts: list[Part]
    footprint: tuple[float, float]
    height: float
    size_word: str
    top_height: float | None = None


Builder = Callable[[np.random.Generator, RGB], Built]


def _shade(rgb: RGB, k: float) -> RGB:
    r, g, b = (min(1.0, c * k) for c in rgb)
    return (r, g, b)


def _size_word(scale: float) -> str:
    return "small" if scale < 0.94 else "large" if scale > 1.06 else "medium"


def _box(cx: float, cy: float, cz: float, w: float, d: float, h: float, rgb: RGB, glossy: bool = False) -> Part:
    return Part("box", (cx, cy, cz), (w, d, h), rgb, glossy)


def _legs(w: float, d: float, h: float, t: float, rgb: RGB) -> list[Part]:
    return [_box(sx * (w / 2 - t / 2), sy * (d / 2 - t / 2), h / 2, t, t, h, rgb) for sx in (-1, 1) for sy in (-1, 1)]


def chair(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.86, 1.14)
    w = d = 0.46 * s
    seat = 0.45
    parts = [*_legs(w, d, seat - 0.05, 0.04, _shade(rgb, 0.6)), _box(0, 0, seat - 0.025, w, d, 0.05, rgb),
             _box(0, d / 2 - 0.025, seat + 0.24, w, 0.05, 0.48, rgb)]
    return Built(parts, (w, d), seat + 0.48, _size_word(s))


def _table(rng: np.random.Generator, rgb: RGB, w0: float, d0: float, h: float) -> Built:
    s = rng.uniform(0.85, 1.15)
    w, d = w0 * s, d0 * rng.uniform(0.92, 1.08)
    parts = [*_legs(w - 0.06, d - 0.06, h - 0.04, 0.05, _shade(rgb, 0.7)), _box(0, 0, h - 0.02, w, d, 0.04, rgb)]
    return Built(parts, (w, d), h, _size_word(s), top_height=h)


def table(rng: np.random.Generator, rgb: RGB) -> Built:
    return _table(rng, rgb, 1.3, 0.8, 0.75)


def coffee_table(rng: np.random.Generator, rgb: RGB) -> Built:
    return _table(rng, rgb, 1.0, 0.55, 0.42)


def desk(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.88, 1.12)
    w, d, h = 1.25 * s, 0.65, 0.74
    side = _shade(rgb, 0.8)
    parts = [_box(-w / 2 + 0.02, 0, (h - 0.03) / 2, 0.04, d, h - 0.03, side),
             _box(w / 2 - 0.22, 0, (h - 0.03) / 2, 0.4, d, h - 0.03, side),
             _box(w / 2 - 0.22, -d / 2 - 0.005, h * 0.55, 0.3, 0.01, 0.12, _shade(rgb, 0.5)),
             _box(0, 0, h - 0.015, w, d, 0.03, rgb)]
    return Built(parts, (w, d + 0.01), h, _size_word(s), top_height=h)


def _seating(rgb: RGB, w: float, s: float) -> Built:
    d, seat, back_h, arm_w = 0.88, 0.42, 0.82, 0.18
    base = _shade(rgb, 0.8)
    parts = [_box(0, 0, 0.06, w - 0.06, d - 0.06, 0.12, _shade(rgb, 0.4)),
             _box(0, -0.1, (seat + 0.12) / 2, w - 2 * arm_w, d - 0.2, seat - 0.12, rgb),
             _box(0, d / 2 - 0.1, (back_h + 0.12) / 2, w, 0.2, back_h - 0.12, base),
             _box(-w / 2 + arm_w / 2, -0.1, 0.33, arm_w, d - 0.2, 0.42, base),
             _box(w / 2 - arm_w / 2, -0.1, 0.33, arm_w, d - 0.2, 0.42, base)]
    return Built(parts, (w, d), back_h, _size_word(s), top_height=seat)


def sofa(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.85, 1.15)
    return _seating(rgb, 1.9 * s, s)


def armchair(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.9, 1.1)
    return _seating(rgb, 0.88 * s, s)


def bed(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.85, 1.15)
    w, d = (1.0 if rng.random() < 0.3 else 1.6) * s, 2.05
    frame = _shade(rgb, 0.55)
    parts = [_box(0, 0, 0.15, w, d, 0.3, frame), _box(0, -0.02, 0.4, w - 0.06, d - 0.1, 0.2, rgb),
             _box(0, d / 2 - 0.04, 0.5, w, 0.08, 1.0, frame)]
    return Built(parts, (w, d), 1.0, _size_word(s), top_height=0.5)


def pillow(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.85, 1.15)
    w, d, h = 0.5 * s, 0.34 * s, 0.13
    return Built([_box(0, 0, h / 2, w, d, h, rgb)], (w, d), h, _size_word(s))


def cabinet(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.85, 1.15)
    w, d, h = 0.9 * s, 0.45, rng.uniform(0.6, 0.85)
    handle = _shade(rgb, 0.45)
    parts = [_box(0, 0.005, h / 2, w, d - 0.01, h, rgb), _box(0, -d / 2 + 0.005, h / 2, 0.01, 0.01, h - 0.06, handle),
             _box(-0.06, -d / 2 + 0.0, h * 0.6, 0.03, 0.01, 0.12, handle),
             _box(0.06, -d / 2 + 0.0, h * 0.6, 0.03, 0.01, 0.12, handle)]
    return Built(parts, (w, d), h, _size_word(s), top_height=h)


def nightstand(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.9, 1.1)
    w, d, h = 0.45 * s, 0.4, 0.55
    return Built([_box(0, 0.005, h / 2, w, d - 0.01, h, rgb),
                  _box(0, -d / 2 + 0.005, h * 0.7, w * 0.8, 0.01, 0.15, _shade(rgb, 0.7))],
                 (w, d), h, _size_word(s), top_height=h)


def bookshelf(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.88, 1.12)
    w, d, h, t = 0.85 * s, 0.32, rng.uniform(1.5, 1.8), 0.03
    parts = [_box(-w / 2 + t / 2, 0, h / 2, t, d, h, rgb), _box(w / 2 - t / 2, 0, h / 2, t, d, h, rgb),
             _box(0, d / 2 - 0.01, h / 2, w - 2 * t, 0.02, h, _shade(rgb, 0.6))]
    for k in range(5):
        z = 0.05 + k * (h - 0.08) / 4
        parts.append(_box(0, 0, z, w - 2 * t, d - 0.02, t, rgb))
    return Built(parts, (w, d), h, _size_word(s))


def lamp(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.9, 1.1)
    h = 1.25 * s
    metal = (0.25, 0.25, 0.27)
    parts = [Part("cylinder", (0, 0, 0.015), (0.3, 0.3, 0.03), metal, True),
             Part("cylinder", (0, 0, h / 2), (0.03, 0.03, h - 0.1), metal, True),
             Part("cylinder", (0, 0, h - 0.14), (0.4, 0.4, 0.28), rgb)]
    return Built(parts, (0.4, 0.4), h, _size_word(s))


def monitor(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.85, 1.15)
    w, h = 0.55 * s, 0.34 * s
    parts = [_box(0, 0.02, 0.01, 0.22, 0.18, 0.02, rgb), _box(0, 0.06, 0.12, 0.04, 0.03, 0.22, rgb),
             _box(0, 0.02, 0.12 + h / 2, w, 0.03, h, rgb), _box(0, 0.0045, 0.12 + h / 2, w - 0.02, 0.001, h - 0.02,
                                                                (0.03, 0.03, 0.04), True)]
    return Built(parts, (w, 0.18), 0.12 + h, _size_word(s))


def tv(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.85, 1.15)
    w, h = 1.1 * s, 0.64 * s
    parts = [_box(0, 0.03, 0.015, 0.4, 0.22, 0.03, rgb), _box(0, 0.05, 0.06, 0.06, 0.04, 0.1, rgb),
             _box(0, 0.03, 0.1 + h / 2, w, 0.05, h, rgb), _box(0, 0.0045, 0.1 + h / 2, w - 0.03, 0.001, h - 0.03,
                                                               (0.02, 0.02, 0.03), True)]
    return Built(parts, (w, 0.22), 0.1 + h, _size_word(s))


def laptop(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.9, 1.1)
    w, d = 0.33 * s, 0.23 * s
    parts = [_box(0, 0, 0.01, w, d, 0.02, rgb), _box(0, d / 2 - 0.005, 0.02 + 0.11 * s, w, 0.01, 0.22 * s, rgb)]
    return Built(parts, (w, d), 0.02 + 0.22 * s, _size_word(s))


def trash_can(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.85, 1.15)
    r, h = 0.15 * s, 0.38 * s
    return Built([Part("cylinder", (0, 0, h / 2), (2 * r, 2 * r, h), rgb),
                  Part("cylinder", (0, 0, h - 0.01), (2 * r + 0.02, 2 * r + 0.02, 0.02), _shade(rgb, 0.7))],
                 (2 * r + 0.02, 2 * r + 0.02), h, _size_word(s))


def box(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.75, 1.25)
    w, d, h = 0.42 * s, 0.32 * s * rng.uniform(0.9, 1.1), 0.3 * s
    return Built([_box(0, 0, h / 2, w, d, h, rgb), _box(0, 0, h - 0.002, 0.06, d + 0.002, 0.004, _shade(rgb, 0.8))],
                 (w, d + 0.002), h, _size_word(s), top_height=h)


def ottoman(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.88, 1.12)
    w = 0.52 * s
    parts = [*_legs(w - 0.04, w - 0.04, 0.06, 0.04, (0.2, 0.15, 0.1)), _box(0, 0, 0.06 + 0.17, w, w, 0.34, rgb)]
    return Built(parts, (w, w), 0.4, _size_word(s))


def plant(rng: np.random.Generator, rgb: RGB) -> Built:
    s = rng.uniform(0.8, 1.2)
    pot_h, r = 0.32 * s, 0.14 * s
    leaves = (0.13, 0.42, 0.16)
    parts = [Part("cylinder", (0, 0, pot_h / 2), (2 * r, 2 * r, pot_h), rgb),
             Part("cylinder", (0, 0, pot_h + 0.3 * s), (0.55 * s, 0.55 * s, 0.6 * s), leaves),
             Part("ellipsoid", (0, 0, pot_h + 0.6 * s), (0.4 * s, 0.4 * s, 0.2 * s), _shade(leaves, 1.2))]
    return Built(parts, (0.55 * s, 0.55 * s), pot_h + 0.65 * s, _size_word(s))


BUILDERS: dict[str, Builder] = {
    "chair": chair, "table": table, "coffee table": coffee_table, "desk": desk, "sofa": sofa,
    "armchair": armchair, "bed": bed, "pillow": pillow, "cabinet": cabinet, "nightstand": nightstand,
    "bookshelf": bookshelf, "lamp": lamp, "monitor": monitor, "tv": tv, "laptop": laptop,
    "trash can": trash_can, "box": box, "ottoman": ottoman, "plant": plant,
}

CLASS_COLORS: dict[str, tuple[str, ...]] = {
    "chair": ("red", "blue", "green", "black", "white", "brown", "yellow", "gray"),
    "table": ("brown", "white", "black", "beige", "gray"),
    "coffee table": ("brown", "white", "black", "beige"),
    "desk": ("brown", "white", "black", "gray", "beige"),
    "sofa": ("gray", "blue", "red", "beige", "green", "brown"),
    "armchair": ("red", "blue", "green", "gray", "beige", "orange"),
    "bed": ("white", "blue", "beige", "gray", "pink", "purple"),
    "pillow": ("white", "red", "blue", "yellow", "green", "orange", "pink", "purple"),
    "cabinet": ("brown", "white", "gray", "black", "beige"),
    "nightstand": ("brown", "white", "black", "beige"),
    "bookshelf": ("brown", "white", "black", "beige"),
    "lamp": ("white", "beige", "yellow", "red", "blue"),
    "monitor": ("black", "gray", "white"),
    "tv": ("black", "gray"),
    "laptop": ("gray", "black", "white"),
    "trash can": ("gray", "black", "blue", "green", "white"),
    "box": ("brown", "beige", "white", "red", "blue"),
    "ottoman": ("red", "blue", "gray", "beige", "green", "orange"),
    "plant": ("white", "gray", "orange", "brown", "blue"),
}

__all__ = ["BUILDERS", "CLASS_COLORS", "COLORS", "DARK_COLORS", "RGB", "Built", "Part"]
