"""The picture of the box: its 8 corners projected by the geometry service into a few frames, drawn there by the
vision service."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from tab_agent.pipeline.endpoints import GEOMETRY_PROJECT, VISION_BOX_VIEWS
from tab_agent.pipeline.run import Run
from tab_schemas.geometry import ProjectRequest, ProjectResponse
from tab_schemas.vision import BoxView, BoxViewsRequest, BoxViewsResponse

#: Frames the picture shows at most (`BoxViewsRequest.views`).
MAX_VIEWS = 8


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
    """Have jobs/<id>/box_views.png drawn (2x2 tiles) and return its reference; None when there is no box.

    Geometry projects the corners, vision draws the edges (`POST /v1/box-views`): the agent never touches pixels.
    """
    state = run.state
    if state.bbox is None or state.bbox.aabb is None or not frames:
        return None
    corners = state.bbox.aabb.corners
    proj = await run.meter.call("geometry", GEOMETRY_PROJECT, ProjectRequest(
        scene_id=state.scene.scene_id, points=corners, frames=list(frames)), ProjectResponse)
    views = [BoxView(frame=fp.frame, pixels=fp.pixels, depths=[d if math.isfinite(d) else -1.0 for d in fp.depths])
             for fp in proj.results[:MAX_VIEWS]]
    if not views:
        return None
    request = BoxViewsRequest(scene_id=state.scene.scene_id, views=views, edges=box_edges(corners),
                              out=f"{run.job_dir_ref}/box_views.png")
    drawn = await run.meter.call("vision", VISION_BOX_VIEWS, request, BoxViewsResponse)
    return drawn.image


__all__ = ["box_edges", "draw_box_views", "pick_frames"]
