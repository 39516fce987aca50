"""POST /v1/centroid-complete."""

from __future__ import annotations

from fastapi import APIRouter

from tab_common.routes import declared_route
from tab_geometry.api.deps import GeometryDep
from tab_schemas.endpoints import GEOMETRY_CENTROID_COMPLETE
from tab_schemas.geometry import CentroidCompleteRequest, CentroidCompleteResponse

router = APIRouter(tags=["geometry"])


@declared_route(router, GEOMETRY_CENTROID_COMPLETE)
def centroid_complete(body: CentroidCompleteRequest, geometry: GeometryDep) -> CentroidCompleteResponse:
    """Multi-view geometric expansion: frames where the target is visible, with point prompts."""
    return geometry.centroid_complete(body)
