"""Objects the routers take from app.state, and the one way a router runs blocking model work."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from fastapi import Request
from starlette.concurrency import run_in_threadpool

from tab_vision.limits import ConcurrencyLimit
from tab_vision.service import VisionService

T = TypeVar("T")


def get_service(request: Request) -> VisionService:
    return request.app.state.vision


async def run_limited(request: Request, fn: Callable[[], T]) -> T:
    """Run `fn` in a worker thread inside the replica's concurrency limit (429 busy when full)."""
    limit: ConcurrencyLimit = request.app.state.limit
    async with limit.slot():
        return await run_in_threadpool(fn)


__all__ = ["get_service", "run_limited"]
