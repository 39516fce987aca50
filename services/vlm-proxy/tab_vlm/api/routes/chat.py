"""The planner's text-only chat step (ReAct)."""

from __future__ import annotations

from fastapi import APIRouter

from tab_schemas.vlm import ChatRequest, ChatResponse
from tab_vlm.api.deps import ServiceDep

router = APIRouter(prefix="/v1", tags=["vlm"])


@router.post("/chat", response_model=ChatResponse)
async def chat(body: ChatRequest, service: ServiceDep) -> ChatResponse:
    """The next planner reply for these messages (temperature from settings, no parsing)."""
    return await service.chat(body)
