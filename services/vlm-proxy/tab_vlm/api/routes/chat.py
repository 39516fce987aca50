"""The planner's text-only chat step (ReAct)."""

from __future__ import annotations

from fastapi import APIRouter

from tab_common.routes import declared_route
from tab_schemas.endpoints import VLM_CHAT
from tab_schemas.vlm import ChatRequest, ChatResponse
from tab_vlm.api.deps import ServiceDep

router = APIRouter(tags=["vlm"])


@declared_route(router, VLM_CHAT)
async def chat(body: ChatRequest, service: ServiceDep) -> ChatResponse:
    """The next planner reply for these messages (temperature from settings, no parsing)."""
    return await service.chat(body)
