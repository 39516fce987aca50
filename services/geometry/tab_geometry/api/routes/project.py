"""POST /v1/project."""

from __future__ import annotations

from fastapi import APIRouter

from tab_common.routes import declared_route
from tab_geometry.api.deps import GeometryDep
from tab_schemas.endpoints import GEOMETRY_PROJECT
from tab_schemas.geometry import ProjectRequest, ProjectResponse

router = APIRouter(tags=["geometry"])


@declared_route(router, GEOMETRY_PROJECT)
def project(body: ProjectRequest, geometry: GeometryDep) -> ProjectResponse:
    """Project aligned points into frames: pixels, depths, visibility."""
    return geometry.project(body)
