"""POST /v1/bbox."""

from __future__ import annotations

from fastapi import APIRouter

from tab_common.routes import declared_route
from tab_geometry.api.deps import GeometryDep
from tab_schemas.endpoints import GEOMETRY_BBOX
from tab_schemas.geometry import BBoxRequest, BBoxResponse

router = APIRouter(tags=["geometry"])


@declared_route(router, GEOMETRY_BBOX)
def bbox(body: BBoxRequest, geometry: GeometryDep) -> BBoxResponse:
    """Axis-aligned and gravity-aligned oriented boxes of a cloud artifact."""
    return geometry.bbox(body)
