"""Injectable dependencies: routes declare what they need; tests override them via `app.dependency_overrides`."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from tab_vlm.service import VLMService


def get_service(request: Request) -> VLMService:
    return request.app.state.service


ServiceDep = Annotated[VLMService, Depends(get_service)]

__all__ = ["ServiceDep", "get_service"]
