"""POST /v1/segment, /v1/segment-points, /v1/detect."""

from __future__ import annotations

from fastapi import APIRouter, Request

from tab_schemas.vision import (
    DetectRequest,
    DetectResponse,
    SegmentPointsRequest,
    SegmentPointsResponse,
    SegmentRequest,
    SegmentResponse,
)
from tab_vision.api.deps import get_service, run_limited

router = APIRouter(prefix="/v1", tags=["vision"])


@router.post("/segment", response_model=SegmentResponse)
async def segment(body: SegmentRequest, request: Request) -> SegmentResponse:
    """Every instance of a text prompt in each frame (masks as PNG artifacts unless presence_only)."""
    service = get_service(request)
    return await run_limited(request, lambda: service.segment(body))


@router.post("/segment-points", response_model=SegmentPointsResponse)
async def segment_points(body: SegmentPointsRequest, request: Request) -> SegmentPointsResponse:
    """One mask per point/box prompt."""
    service = get_service(request)
    return await run_limited(request, lambda: service.segment_points(body))


@router.post("/detect", response_model=DetectResponse)
async def detect(body: DetectRequest, request: Request) -> DetectResponse:
    """Open-vocabulary boxes of a text prompt in each frame."""
    service = get_service(request)
    return await run_limited(request, lambda: service.detect(body))
