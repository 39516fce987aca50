"""POST /v1/centroid-complete."""

from __future__ import annotations

from fastapi import APIRouter

from tab_geometry.api.deps import GeometryDep
from tab_schemas.geometry import CentroidCompleteRequest, CentroidCompleteResponse

router = APIRouter(prefix="/v1", tags=["geometry"])


@router.post("/centroid-complete", response_model=CentroidCompleteResponse)
def centroid_complete(body: CentroidCompleteRequest, geometry: GeometryDep) -> CentroidCompleteResponse:
    """Multi-view geometric expansion: frames where the target is visible, with point prompts."""
    return geometry.centroid_complete(body)
