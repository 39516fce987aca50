"""Assemble the agent API: routers, lifespan-owned Redis store, saq queue and tool clients, readiness."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from redis.exceptions import RedisError

from tab_agent import __version__
from tab_agent.api.main import PUBLIC_ROUTERS, ROUTERS
from tab_agent.api.sse import StreamSlots
from tab_agent.clients.tools import ToolClientPool
from tab_agent.config import Settings
from tab_agent.jobs.queue import make_queue
from tab_agent.jobs.store import make_store
from tab_agent.metrics import refresh_queue_gauges
from tab_agent.readiness import ADVISORY, READINESS
from tab_common.app import build_app
from tab_common.auth import ApiKeyRing, get_tenant
from tab_schemas.endpoints import API_PREFIX
from tab_schemas.scene import SceneRegisterRequest

log = logging.getLogger(__name__)

#: Longest wait for one shutdown step (tool clients, queue, store).
SHUTDOWN_STEP_S = 5.0


def create_app(settings: Settings | None = None) -> FastAPI:
    """The agent API; serving objects are created in the lifespan and kept on app.state."""
    settings = settings or Settings()
    keyring = ApiKeyRing(
        settings.api_keys.get_secret_value() if settings.api_keys else None, settings.api_keys_file,
        default_jobs=settings.tenant_max_jobs_in_flight, default_storage_mb=settings.tenant_max_storage_mb,
    )
    if keyring.open_mode:
        log.warning("agent runs in OPEN MODE: no API keys configured (TAB_AGENT_API_KEYS, TAB_AGENT_API_KEYS_FILE); "
                    "every caller is tenant 'default' (local development only; see docs/security.md)")

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = make_store(settings)
        streams = make_store(settings, settings.sse_redis_connections)
        queue = make_queue(settings, store)
        await queue.connect()
        app.state.store, app.state.queue, app.state.tools = store, queue, ToolClientPool(settings)
        app.state.streams, app.state.stream_slots = streams, StreamSlots(settings.max_sse_streams)
        try:
            yield
        finally:
            # saq's disconnect can wait forever on a pub/sub unsubscribe; shutdown must not.
            for close in (app.state.tools.aclose, queue.disconnect, store.close, streams.close):
                try:
                    async with asyncio.timeout(SHUTDOWN_STEP_S):
                        await close()
                except TimeoutError:
                    log.warning("shutdown step %s timed out", close.__qualname__)

    async def scrape(app: FastAPI) -> None:
        await refresh_queue_gauges(app.state.queue)

    app = build_app(
        service="agent", version=__version__, routers=ROUTERS, lifespan=lifespan, readiness=READINESS,
        advisory=ADVISORY, on_scrape=scrape, state={"settings": settings, "keyring": keyring}, settings=settings,
        guard=get_tenant, uploads={f"{API_PREFIX}/scenes": (settings.max_upload_mb << 20) + (1 << 20)},
        extra_schemas=[SceneRegisterRequest], unavailable=[RedisError],
    )
    # Without a key: a browser must load the viewer before it can ask its user for one.
    for router in PUBLIC_ROUTERS:
        app.include_router(router)
    return app


__all__ = ["create_app"]
