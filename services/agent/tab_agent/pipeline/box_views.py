"""The picture of the box: its 8 corners projected by the geometry service into a few frames, drawn with Pillow."""

from __future__ import annotations

import io
import itertools
from collections.abc import Sequence

from PIL import Image, ImageDraw

from tab_agent.pipeline.endpoints import GEOMETRY_PROJECT
from tab_agent.pipeline.run import Run
from tab_common.artifacts import atomic_write_bytes
from tab_schemas.geometry import ProjectRequest, ProjectResponse

TILE = (648, 484)


def box_edges(corners: Sequence[Sequence[float]]) -> list[tuple[int, int]]:
    """Pairs of corners of an axis-aligned box that differ in exactly one coordinate: its 12 edges, any order."""
    return [(i, j) for i, j in itertools.combinations(range(len(corners)), 2)
            if sum(abs(a - b) > 1e-9 for a, b in zip(corners[i], corners[j], strict=True)) == 1]


def pick_frames(frames: Sequence[int], reference: int | None, count: int = 4) -> list[int]:
    """The reference frame and others spread over the used frames."""
    rest = [f for f in sorted(set(frames)) if f != reference]
    step = max(1, len(rest) // max(1, count - 1))
    chosen = ([reference] if reference is not None else []) + rest[::step]
    return chosen[:count]


async def draw_box_views(run: Run, frames: Sequence[int]) -> str | None:
    """Write jobs/<id>/box_views.png (2x2 tiles) and return its reference; None when there is no box."""
    state = run.state
    if state.bbox is None or state.bbox.aabb is None or not frames:
        return None
    corners = state.bbox.aabb.corners
    proj = await run.meter.call("geometry", GEOMETRY_PROJECT, ProjectRequest(
        scene_id=state.scene.scene_id, points=corners, frames=list(frames)), ProjectResponse)
    edges = box_edges(corners)
    sheet = Image.new("RGB", (TILE[0] * 2, TILE[1] * ((len(proj.results) + 1) // 2)))
    for k, fp in enumerate(proj.results):
        with Image.open(run.ctx.data_root / state.color(fp.frame)) as src:
            img = src.convert("RGB")
        draw = ImageDraw.Draw(img)
        for i, j in edges:
            if fp.depths[i] > 0 and fp.depths[j] > 0:
                draw.line([tuple(fp.pixels[i]), tuple(fp.pixels[j])], fill=(0, 255, 0), width=5)
        draw.text((12, 12), f"frame {fp.frame}", fill=(255, 255, 0))
        sheet.paste(img.resize(TILE), ((k % 2) * TILE[0], (k // 2) * TILE[1]))
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    ref = f"{run.job_dir_ref}/box_views.png"
    atomic_write_bytes(run.ctx.data_root / ref, buf.getvalue())
    return ref


__all__ = ["box_edges", "draw_box_views", "pick_frames"]
