"""App assembly of the vision service: backends are loaded once in the lifespan and kept on app.state."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from tab_common.app import ReadinessCheck, build_app
from tab_schemas.common import CheckResult
from tab_vision import __version__
from tab_vision.api.routes import marks, segment
from tab_vision.backends.registry import BackendRegistry
from tab_vision.config import Settings
from tab_vision.limits import ConcurrencyLimit
from tab_vision.service import VisionService


def _backend_check(name: str) -> ReadinessCheck:
    async def check(app: FastAPI) -> CheckResult:
        registry: BackendRegistry | None = getattr(app.state, "registry", None)
        state = registry.states.get(name) if registry else None
        if state is None:
            return CheckResult(name=f"backend:{name}", ok=False, detail="not loaded yet")
        if state.backend is None:
            return CheckResult(name=f"backend:{name}", ok=False, detail=state.error)
        b = state.backend
        detail = f"{b.model_id} on {b.device}/{b.dtype}; loaded and warmed in {state.load_s:.2f}s"
        return CheckResult(name=f"backend:{name}", ok=state.warm, detail=detail)

    return check


def create_app(settings: Settings | None = None, registry: BackendRegistry | None = None) -> FastAPI:
    """The vision app; pass `registry` to serve pre-built backends (tests, benchmarks) instead of loading."""
    settings = settings or Settings()
    names = list(registry.states) if registry is not None else settings.backends

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        reg = registry or BackendRegistry(settings)
        if registry is None:
            await run_in_threadpool(reg.load)
        app.state.registry = reg
        app.state.vision = VisionService(settings.data_dir, reg, batch_size=settings.batch_size,
                                         embedding_cache_mb=settings.embedding_cache_mb)
        app.state.limit = ConcurrencyLimit(settings.max_concurrency, settings.retry_after_s)
        yield

    return build_app(service="vision", version=__version__, routers=[segment.router, marks.router],
                     lifespan=lifespan, readiness=[_backend_check(n) for n in names], settings=settings)


__all__ = ["create_app"]
