"""Procedural room layouts in the aligned frame: floor at z = 0, room centred on the origin, walls on the axes.

Furniture comes in groups (a bed with pillows and nightstands, a desk with a monitor and a chair, a dining
table with chairs, ...) placed against walls or in the middle by rejection sampling of footprints, so
objects never interpenetrate and things that rest on others sit exactly on their support's top surface.
Yaws are multiples of 90 degrees, so each object's mesh bounds are its tight axis-aligned box.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tab_sim.assets import BUILDERS, CLASS_COLORS, COLORS, DARK_COLORS, Built, Part

WALL_T = 0.1
CLEARANCE = 0.08


@dataclass
class SceneObject:
    id: int
    label: str
    color: str
    parts: list[Part]
    size_word: str = "medium"
    parent_id: int | None = None
    structural: bool = False
    glossy: bool = False
    dark: bool = False


@dataclass
class Room:
    width: float
    depth: float
    height: float
    objects: list[SceneObject] = field(default_factory=list)


@dataclass
class _Member:
    label: str
    built: Built
    color: str
    offset: tuple[float, float, float]
    yaw_quarters: int = 0
    parent: int | None = None


def _rotate(x: float, y: float, quarters: int) -> tuple[float, float]:
    for _ in range(quarters % 4):
        x, y = -y, x
    return x, y


def _place(part: Part, dx: float, dy: float, dz: float, quarters: int) -> Part:
    cx, cy = _rotate(part.center[0], part.center[1], quarters)
    w, d = (part.size[1], part.size[0]) if quarters % 2 else (part.size[0], part.size[1])
    return Part(part.kind, (cx + dx, cy + dy, part.center[2] + dz), (w, d, part.size[2]), part.color, part.glossy)


class _Layout:
    """Objects placed so far and their occupied footprints (x0, y0, x1, y1)."""

    def __init__(self, rng: np.random.Generator, room: Room) -> None:
        self.rng = rng
        self.room = room
        self.rects: list[tuple[float, float, float, float]] = []

    def member(self, label: str, offset: tuple[float, float, float] = (0, 0, 0), quarters: int = 0,
               parent: int | None = None, avoid: tuple[str, ...] = ()) -> _Member:
        choices = [c for c in CLASS_COLORS[label] if c not in avoid] or list(CLASS_COLORS[label])
        color = str(self.rng.choice(choices))
        return _Member(label, BUILDERS[label](self.rng, COLORS[color]), color, offset, quarters, parent)

    def _world(self, members: list[_Member], x: float, y: float, quarters: int) -> list[list[Part]]:
        out = []
        for m in members:
            ox, oy = _rotate(m.offset[0], m.offset[1], quarters)
            out.append([_place(p, x + ox, y + oy, m.offset[2], quarters + m.yaw_quarters) for p in m.built.parts])
        return out

    def try_place(self, members: list[_Member], x: float, y: float, quarters: int) -> bool:
        """Place the group with its anchor's origin at (x, y); refuse overlaps with the walls or others."""
        placed = self._world(members, x, y, quarters)
        pts = np.array([[p.center[0] + s * p.size[0] / 2, p.center[1] + s * p.size[1] / 2]
                        for parts in placed for p in parts for s in (-1, 1)])
        rect = (*pts.min(axis=0), *pts.max(axis=0))
        hw, hd = self.room.width / 2, self.room.depth / 2
        if rect[0] < -hw or rect[1] < -hd or rect[2] > hw or rect[3] > hd:
            return False
        c = CLEARANCE
        for r in self.rects:
            if rect[0] < r[2] + c and r[0] < rect[2] + c and rect[1] < r[3] + c and r[1] < rect[3] + c:
                return False
        self.rects.append(rect)
        base = len(self.room.objects)
        for m, parts in zip(members, placed, strict=True):
            self.room.objects.append(SceneObject(
                id=len(self.room.objects), label=m.label, color=m.color, parts=parts, size_word=m.built.size_word,
                parent_id=None if m.parent is None else base + m.parent,
                glossy=any(p.glossy for p in parts), dark=m.color in DARK_COLORS))
        return True

    def against_wall(self, members: list[_Member], attempts: int = 40) -> bool:
        """Back of the anchor (local +y) flush with a random wall, at a random position along it."""
        anchor = members[0].built
        hw, hd = self.room.width / 2, self.room.depth / 2
        for _ in range(attempts):
            wall = int(self.rng.integers(4))
            half_len = hw if wall in (0, 2) else hd
            along = self.rng.uniform(-half_len + 0.3, half_len - 0.3)
            inset = (hd if wall in (0, 2) else hw) - anchor.footprint[1] / 2 - 0.01
            x, y, quarters = [(along, inset, 0), (-inset, along, 1), (along, -inset, 2), (inset, along, 3)][wall]
            if self.try_place(members, x, y, quarters):
                return True
        return False

    def in_middle(self, members: list[_Member], attempts: int = 30) -> bool:
        hw, hd = self.room.width / 2, self.room.depth / 2
        for _ in range(attempts):
            x, y = self.rng.uniform(-hw * 0.25, hw * 0.25), self.rng.uniform(-hd * 0.25, hd * 0.25)
            if self.try_place(members, x, y, int(self.rng.integers(4))):
                return True
        return False


def _on_top(lay: _Layout, label: str, support: _Member, x: float, y: float, quarters: int = 0,
            avoid: tuple[str, ...] = ()) -> _Member:
    top = support.built.top_height or support.built.height
    return lay.member(label, (support.offset[0] + x, support.offset[1] + y, support.offset[2] + top), quarters,
                      parent=0, avoid=avoid)


def _bed_group(lay: _Layout) -> list[_Member]:
    bed = lay.member("bed")
    w, d = bed.built.footprint
    n = min(int(lay.rng.integers(1, 4)), int((w - 0.64) / 0.6) + 1)
    xs = [0.0] if n == 1 else list(np.linspace(-w / 2 + 0.32, w / 2 - 0.32, n))
    pillow_color = ("white",) if lay.rng.random() < 0.4 else ()
    group = [bed] + [_on_top(lay, "pillow", bed, float(x), d / 2 - 0.35, avoid=pillow_color) for x in xs]
    for side in (-1, 1)[: int(lay.rng.integers(1, 3))]:
        stand = lay.member("nightstand")
        group.append(_Member("nightstand", stand.built, stand.color,
                             (side * (w / 2 + stand.built.footprint[0] / 2 + 0.05), d / 2 - 0.2, 0)))
    return group


def _sofa_group(lay: _Layout) -> list[_Member]:
    sofa = lay.member("sofa")
    w, d = sofa.built.footprint
    group = [sofa] + [_on_top(lay, "pillow", sofa, sx * (w / 2 - 0.5), 0.05) for sx in (-1, 1)
                      if lay.rng.random() < 0.8]
    if lay.rng.random() < 0.85:
        ct = lay.member("coffee table")
        group.append(_Member(ct.label, ct.built, ct.color, (0, -d / 2 - 0.45 - ct.built.footprint[1] / 2, 0)))
    return group


def _desk_group(lay: _Layout) -> list[_Member]:
    desk = lay.member("desk")
    w, d = desk.built.footprint
    group = [desk]
    if lay.rng.random() < 0.75:
        group.append(_on_top(lay, "monitor", desk, -w * 0.15, d / 2 - 0.15))
    if lay.rng.random() < 0.7:
        group.append(_on_top(lay, "laptop", desk, w * 0.25, -0.05))
    ch = lay.member("chair")
    group.append(_Member("chair", ch.built, ch.color, (0, -d / 2 - 0.3 - ch.built.footprint[1] / 2, 0), 2))
    return group


def _cabinet_group(lay: _Layout) -> list[_Member]:
    cab = lay.member("cabinet")
    group = [cab]
    roll = lay.rng.random()
    if roll < 0.4:
        tv = _on_top(lay, "tv", cab, 0, 0)
        if tv.built.footprint[0] <= cab.built.footprint[0] + 0.3:
            group.append(tv)
    elif roll < 0.75:
        group.append(_on_top(lay, "box", cab, cab.built.footprint[0] * 0.2, 0))
    return group


def _dining_group(lay: _Layout) -> list[_Member]:
    tab = lay.member("table")
    w, d = tab.built.footprint
    group = [tab]
    if lay.rng.random() < 0.4:
        group.append(_on_top(lay, "laptop", tab, -w * 0.2, 0.05, quarters=2))
    seats = [(-w / 4, -1), (w / 4, -1), (-w / 4, 1), (w / 4, 1)][: int(lay.rng.integers(2, 5))]
    for x, side in seats:
        ch = lay.member("chair")
        off = side * (d / 2 + 0.12 + ch.built.footprint[1] / 2)
        group.append(_Member("chair", ch.built, ch.color, (x, off, 0), 2 if side < 0 else 0))
    return group


def _box_stack(lay: _Layout) -> list[_Member]:
    """A box, sometimes with a clearly smaller box on it (so the lower one's top rim stays visible)."""
    base = lay.member("box")
    if lay.rng.random() < 0.4:
        for _ in range(3):
            top = _on_top(lay, "box", base, 0, 0)
            if all(t <= 0.85 * b for t, b in zip(top.built.footprint, base.built.footprint, strict=True)):
                return [base, top]
    return [base]


def _single(label: str) -> Callable[[_Layout], list[_Member]]:
    return lambda lay: [lay.member(label)]


_WALL_GROUPS = [
    (_bed_group, 0.7, 1), (_sofa_group, 0.8, 1), (_desk_group, 0.8, 1), (_cabinet_group, 0.9, 2),
    (_single("bookshelf"), 0.8, 2), (_single("lamp"), 0.9, 2), (_single("plant"), 0.8, 2),
    (_single("trash can"), 0.8, 2), (_box_stack, 0.7, 2), (_single("armchair"), 0.6, 2), (_single("ottoman"), 0.4, 1),
]


def _structure(room: Room, rng: np.random.Generator) -> None:
    w, d, h = room.width, room.depth, room.height
    wall_rgb = COLORS[str(rng.choice(["white", "beige", "gray"]))]
    floor_color = str(rng.choice(["brown", "gray", "beige"]))
    boxes = [("floor", floor_color, COLORS[floor_color], (0, 0, -0.025), (w + 2 * WALL_T, d + 2 * WALL_T, 0.05)),
             ("ceiling", "white", COLORS["white"], (0, 0, h + 0.025), (w + 2 * WALL_T, d + 2 * WALL_T, 0.05))]
    for sx, sy in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        size = (w + 2 * WALL_T, WALL_T, h) if sy else (WALL_T, d + 2 * WALL_T, h)
        center = (sx * (w / 2 + WALL_T / 2), sy * (d / 2 + WALL_T / 2), h / 2)
        boxes.append(("wall", "white", wall_rgb, center, size))
    walls = rng.permutation(4)
    openings = [("door", int(walls[0]), 0.92, 2.05, 1.025)] + [
        ("window", int(k), float(rng.uniform(0.9, 1.5)), 1.2, 1.55) for k in walls[1 : 1 + int(rng.integers(1, 3))]]
    for label, wall, ow, oh, oz in openings:
        horizontal = wall in (0, 2)
        half = (w if horizontal else d) / 2 - ow / 2 - 0.4
        along = float(rng.uniform(-half, half))
        sign = 1 if wall in (0, 3) else -1
        inner = sign * ((d if horizontal else w) / 2 - 0.01)
        center = (along, inner, oz) if horizontal else (inner, along, oz)
        size = (ow, 0.04, oh) if horizontal else (0.04, ow, oh)
        color = "brown" if label == "door" else "blue"
        rgb = COLORS[color] if label == "door" else (0.55, 0.7, 0.85)
        boxes.append((label, color, rgb, center, size))
    for label, color, rgb, center, size in boxes:
        room.objects.append(SceneObject(id=len(room.objects), label=label, color=color, structural=True,
                                        parts=[Part("box", center, size, rgb, label == "window")],
                                        glossy=label == "window"))


def generate_room(rng: np.random.Generator) -> Room:
    """A furnished room; deterministic for a given generator state."""
    room = Room(float(rng.uniform(5.0, 7.0)), float(rng.uniform(4.6, 6.0)), float(rng.uniform(2.6, 2.9)))
    _structure(room, rng)
    lay = _Layout(rng, room)
    for obj in room.objects:
        if obj.label == "door":
            p = obj.parts[0]
            lay.rects.append((p.center[0] - max(p.size[0], 1.0) / 2, p.center[1] - max(p.size[1], 1.0) / 2,
                              p.center[0] + max(p.size[0], 1.0) / 2, p.center[1] + max(p.size[1], 1.0) / 2))
    lay.in_middle(_dining_group(lay))
    for make, prob, most in _WALL_GROUPS:
        for _ in range(int(rng.integers(1, most + 1))):
            if rng.random() < prob:
                lay.against_wall(make(lay))
    return room


__all__ = ["Room", "SceneObject", "generate_room"]
