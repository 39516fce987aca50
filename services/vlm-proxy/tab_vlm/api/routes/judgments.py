"""One route per kind of judgment the method makes (the paper's prompts)."""

from __future__ import annotations

from fastapi import APIRouter

from tab_common.routes import declared_route
from tab_schemas.endpoints import VLM_PARSE_QUERY, VLM_SCENE_FILTER, VLM_SCORE, VLM_SELECT_MARK, VLM_VERIFY_TRACK
from tab_schemas.vlm import (
    ParseQueryRequest,
    ParseQueryResponse,
    SceneFilterRequest,
    SceneFilterResponse,
    ScoreRequest,
    ScoreResponse,
    SelectMarkRequest,
    SelectMarkResponse,
    VerifyTrackRequest,
    VerifyTrackResponse,
)
from tab_vlm.api.deps import ServiceDep

router = APIRouter(tags=["vlm"])


@declared_route(router, VLM_PARSE_QUERY)
async def parse_query(body: ParseQueryRequest, service: ServiceDep) -> ParseQueryResponse:
    """Parse a query into target phrase, attributes, conditions and scene feature."""
    return await service.parse_query(body)


@declared_route(router, VLM_SCENE_FILTER)
async def scene_filter(body: SceneFilterRequest, service: ServiceDep) -> SceneFilterResponse:
    """Does each frame match the query's scene feature? (left/right relaxed to 'next to')."""
    return await service.scene_filter(body)


@declared_route(router, VLM_SCORE)
async def score(body: ScoreRequest, service: ServiceDep) -> ScoreResponse:
    """Score each frame 0..5 for how well it shows the target."""
    return await service.score(body)


@declared_route(router, VLM_VERIFY_TRACK)
async def verify_track(body: VerifyTrackRequest, service: ServiceDep) -> VerifyTrackResponse:
    """Is the boxed target of the reference clip the same instance in the candidate frame?"""
    return await service.verify_track(body)


@declared_route(router, VLM_SELECT_MARK)
async def select_mark(body: SelectMarkRequest, service: ServiceDep) -> SelectMarkResponse:
    """Which numbered mark is the target, or none (-1)."""
    return await service.select_mark(body)
