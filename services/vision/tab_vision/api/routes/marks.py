"""POST /v1/marks, POST /v1/box-views (the pictures the system draws) and GET /v1/backends."""

from __future__ import annotations

from fastapi import APIRouter, Request

from tab_common.grants import check_request_output
from tab_common.routes import declared_route
from tab_schemas.endpoints import VISION_BACKENDS, VISION_BOX_VIEWS, VISION_MARKS
from tab_schemas.vision import BackendList, BoxViewsRequest, BoxViewsResponse, MarksRequest, MarksResponse
from tab_vision.api.deps import get_service, run_limited

router = APIRouter(tags=["vision"])


@declared_route(router, VISION_MARKS)
async def marks(body: MarksRequest, request: Request) -> MarksResponse:
    """Render the Set-of-Marks image (or style 'target': only the chosen box) as a PNG artifact."""
    if body.out is not None:
        check_request_output(request, body.out, suffixes=(".png",))
    service = get_service(request)
    return await run_limited(request, lambda: service.marks(body))


@declared_route(router, VISION_BOX_VIEWS)
async def box_views(body: BoxViewsRequest, request: Request) -> BoxViewsResponse:
    """Draw a box's projected edges into a few frames, two tiles per row, as a PNG artifact (the job's box views)."""
    if body.out is not None:
        check_request_output(request, body.out, suffixes=(".png",))
    service = get_service(request)
    return await run_limited(request, lambda: service.box_views(body))


@declared_route(router, VISION_BACKENDS)
async def backends(request: Request) -> BackendList:
    """Loaded backends per kind, their model, device, dtype and readiness, and the defaults."""
    return get_service(request).registry.info()
