"""POST /v1/reconstruct."""

from __future__ import annotations

from fastapi import APIRouter, Request

from tab_common.grants import check_request_output
from tab_common.routes import declared_route
from tab_geometry.api.deps import GeometryDep
from tab_schemas.endpoints import GEOMETRY_RECONSTRUCT
from tab_schemas.geometry import ReconstructRequest, ReconstructResponse

router = APIRouter(tags=["geometry"])


@declared_route(router, GEOMETRY_RECONSTRUCT)
def reconstruct(body: ReconstructRequest, geometry: GeometryDep, request: Request) -> ReconstructResponse:
    """Fuse masked frames into the target cloud (PLY artifact) and clean it; `out` lies in the granted job folder."""
    check_request_output(request, body.out, suffixes=(".ply",))
    return geometry.reconstruct(body)
