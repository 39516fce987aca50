"""POST /v1/segment, /v1/segment-points, /v1/detect, /v1/encode."""

from __future__ import annotations

from fastapi import APIRouter, Request

from tab_common.routes import declared_route
from tab_schemas.endpoints import VISION_DETECT, VISION_ENCODE, VISION_SEGMENT, VISION_SEGMENT_POINTS
from tab_schemas.vision import (
    DetectRequest,
    DetectResponse,
    EncodeRequest,
    EncodeResponse,
    SegmentPointsRequest,
    SegmentPointsResponse,
    SegmentRequest,
    SegmentResponse,
)
from tab_vision.api.deps import get_service, run_limited

router = APIRouter(tags=["vision"])


@declared_route(router, VISION_SEGMENT)
async def segment(body: SegmentRequest, request: Request) -> SegmentResponse:
    """Every instance of a text prompt in each frame (masks as PNG artifacts unless presence_only)."""
    service = get_service(request)
    return await run_limited(request, lambda: service.segment(body))


@declared_route(router, VISION_SEGMENT_POINTS)
async def segment_points(body: SegmentPointsRequest, request: Request) -> SegmentPointsResponse:
    """One mask per point/box prompt."""
    service = get_service(request)
    return await run_limited(request, lambda: service.segment_points(body))


@declared_route(router, VISION_DETECT)
async def detect(body: DetectRequest, request: Request) -> DetectResponse:
    """Open-vocabulary boxes of a text prompt in each frame."""
    service = get_service(request)
    return await run_limited(request, lambda: service.detect(body))


@declared_route(router, VISION_ENCODE)
async def encode(body: EncodeRequest, request: Request) -> EncodeResponse:
    """Compute and keep the frames' image embeddings now, for the prompts that follow on this replica."""
    service = get_service(request)
    return await run_limited(request, lambda: service.encode(body))
