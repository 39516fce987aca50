"""POST /v1/project."""

from __future__ import annotations

from fastapi import APIRouter

from tab_geometry.api.deps import GeometryDep
from tab_schemas.geometry import ProjectRequest, ProjectResponse

router = APIRouter(prefix="/v1", tags=["geometry"])


@router.post("/project", response_model=ProjectResponse)
def project(body: ProjectRequest, geometry: GeometryDep) -> ProjectResponse:
    """Project aligned points into frames: pixels, depths, visibility."""
    return geometry.project(body)
