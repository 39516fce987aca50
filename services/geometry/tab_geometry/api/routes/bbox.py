"""POST /v1/bbox."""

from __future__ import annotations

from fastapi import APIRouter

from tab_geometry.api.deps import GeometryDep
from tab_schemas.geometry import BBoxRequest, BBoxResponse

router = APIRouter(prefix="/v1", tags=["geometry"])


@router.post("/bbox", response_model=BBoxResponse)
def bbox(body: BBoxRequest, geometry: GeometryDep) -> BBoxResponse:
    """Axis-aligned and gravity-aligned oriented boxes of a cloud artifact."""
    return geometry.bbox(body)
