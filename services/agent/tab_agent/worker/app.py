"""Assemble the agent-worker: Redis, the saq worker and its hooks, the tool clients and the pipeline."""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import httpx
from saq import Worker
from tenacity import AsyncRetrying, before_sleep_log, stop_after_delay, wait_exponential

from tab_agent.clients.tools import ToolClientPool
from tab_agent.config import Settings
from tab_agent.jobs.queue import JOB_FUNCTION, GroundingQueue, make_queue
from tab_agent.jobs.store import JobStore, make_store
from tab_agent.worker.health import create_health_app, embedded_server
from tab_agent.worker.runner import Pipeline, WorkerState, load_pipeline, run_job

log = logging.getLogger(__name__)


async def wait_for_redis(store: JobStore, timeout_s: float = 60.0) -> None:
    """Block until Redis answers, logging each failed try (compose starts services in any order)."""
    async for attempt in AsyncRetrying(
        stop=stop_after_delay(timeout_s), wait=wait_exponential(min=0.1, max=2.0), reraise=True,
        before_sleep=before_sleep_log(log, logging.WARNING),
    ):
        with attempt:
            await store.ping()


def build_worker(
    settings: Settings, pipeline: Pipeline | None = None, *, transport: httpx.AsyncBaseTransport | None = None,
    started: asyncio.Event | None = None,
) -> tuple[Worker[Any], GroundingQueue]:
    """A saq worker whose context carries a `WorkerState` under "tab"; the caller connects and starts it.

    `transport` routes the tool clients (tests: in-process service apps); None is the network. `started` is set
    once the startup hook has run (the worker's readiness).
    """
    # every concurrent job may hold a blocking dequeue and a store call at once
    store = make_store(settings, max(settings.redis_max_connections, 2 * settings.worker_concurrency + 8))
    queue = make_queue(settings, store)
    chosen = pipeline or load_pipeline(settings.pipeline)

    async def startup(ctx: dict[str, Any]) -> None:
        await wait_for_redis(store)
        ctx["tab"] = WorkerState(settings=settings, store=store, pool=ToolClientPool(settings, transport),
                                 pipeline=chosen)
        if started is not None:
            started.set()
        log.info("agent-worker ready", extra={"concurrency": settings.worker_concurrency, "queue": queue.name})

    async def shutdown(ctx: dict[str, Any]) -> None:
        state: WorkerState | None = ctx.get("tab")
        if state is not None:
            await state.pool.aclose()
        await store.close()

    worker: Worker[Any] = Worker(
        queue,
        functions=[(JOB_FUNCTION, run_job)],
        concurrency=settings.worker_concurrency,
        startup=startup,
        shutdown=shutdown,
        timers={"sweep": settings.sweep_interval_s, "schedule": 1, "abort": 1, "worker_info": 10},
        shutdown_grace_period_s=settings.shutdown_grace_s,
    )
    return worker, queue


async def serve_worker(settings: Settings, pipeline: Pipeline | None = None) -> None:
    """Run until SIGINT/SIGTERM (saq installs the handlers); running jobs get `shutdown_grace_s` to finish.

    Beside the worker, its health and metrics endpoint listens on `host:worker_port` (unless the port is 0).
    """
    started = asyncio.Event()
    worker, queue = build_worker(settings, pipeline, started=started)
    await queue.connect()
    health_store = make_store(settings)
    server = embedded_server(create_health_app(health_store, queue, started), settings.host, settings.worker_port)
    serving = asyncio.create_task(server.serve_quietly()) if settings.worker_port else None
    try:
        await worker.start()
    finally:
        if serving is not None:
            server.should_exit = True
            await asyncio.gather(serving, return_exceptions=True)
        await health_store.close()
        await queue.disconnect()


__all__ = ["build_worker", "serve_worker", "wait_for_redis"]
