"""Assemble the agent API: routers, lifespan-owned Redis store, saq queue and tool clients, readiness."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from tab_agent import __version__
from tab_agent.api.main import ROUTERS
from tab_agent.clients.tools import ToolClientPool
from tab_agent.config import Settings
from tab_agent.jobs.queue import make_queue
from tab_agent.readiness import READINESS
from tab_agent.worker.app import make_store
from tab_common.app import build_app


def create_app(settings: Settings | None = None) -> FastAPI:
    """The agent API; serving objects are created in the lifespan and kept on app.state."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = make_store(settings)
        queue = make_queue(settings, store)
        await queue.connect()
        app.state.store, app.state.queue, app.state.tools = store, queue, ToolClientPool(settings)
        try:
            yield
        finally:
            await app.state.tools.aclose()
            await queue.disconnect()
            await store.close()

    return build_app(
        service="agent", version=__version__, routers=ROUTERS, lifespan=lifespan, readiness=READINESS,
        state={"settings": settings},
    )


__all__ = ["create_app"]
