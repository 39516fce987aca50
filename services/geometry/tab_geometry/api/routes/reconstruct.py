"""POST /v1/reconstruct."""

from __future__ import annotations

from fastapi import APIRouter

from tab_geometry.api.deps import GeometryDep
from tab_schemas.geometry import ReconstructRequest, ReconstructResponse

router = APIRouter(prefix="/v1", tags=["geometry"])


@router.post("/reconstruct", response_model=ReconstructResponse)
def reconstruct(body: ReconstructRequest, geometry: GeometryDep) -> ReconstructResponse:
    """Fuse masked frames into the target cloud (PLY artifact) and clean it."""
    return geometry.reconstruct(body)
