"""Assemble a service's FastAPI app: error envelope, health, readiness, metrics, request/job id propagation.

Each service's `main.create_app(settings)` calls `build_app` with its routers and readiness checks, so the
four services expose the same operational surface. HTTP metrics are prometheus-fastapi-instrumentator's
middleware feeding our two metrics (`tab_http_requests_total`, `tab_http_request_seconds`: the names and labels
dashboards use); each request's ids are bound for its log lines (`tab_common.logging`), and one access line is
logged per request.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
import uuid
from collections.abc import Awaitable, Callable, Mapping, Sequence
from contextlib import AbstractAsyncContextManager
from typing import Any

from fastapi import APIRouter, Depends, FastAPI, Request, Response
from fastapi.middleware.cors import CORSMiddleware
from fastapi.routing import APIRoute
from prometheus_client import CONTENT_TYPE_LATEST, Counter, Histogram, generate_latest
from prometheus_fastapi_instrumentator import Instrumentator
from prometheus_fastapi_instrumentator.metrics import Info
from pydantic import BaseModel
from pydantic.json_schema import models_json_schema

from tab_common.auth import ServiceTokens, service_token_guard
from tab_common.errors import ERROR_RESPONSES, install_error_handlers
from tab_common.limits import BodyLimit
from tab_common.logging import JOB_ID_HEADER, REQUEST_ID_HEADER, bound_ids
from tab_common.settings import ServiceSettings
from tab_schemas.common import CheckResult, Health

log = logging.getLogger(__name__)

ReadinessCheck = Callable[[FastAPI], Awaitable[CheckResult]]
#: Runs before each /metrics scrape, to refresh gauges that are read from elsewhere (e.g. queue depth in Redis).
ScrapeHook = Callable[[FastAPI], Awaitable[None]]

HTTP_REQUESTS = Counter(
    "tab_http_requests_total", "HTTP requests served", ["service", "method", "route", "status"]
)
HTTP_LATENCY = Histogram(
    "tab_http_request_seconds", "HTTP request latency", ["service", "method", "route"],
    buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60),
)


def _operation_id(route: APIRoute) -> str:
    """Stable OpenAPI operation ids: `<tag>-<function>` (clients and contract tests key on them)."""
    tag = route.tags[0] if route.tags else "default"
    return f"{tag}-{route.name}"


def build_app(
    *,
    service: str,
    version: str,
    routers: Sequence[APIRouter],
    lifespan: Callable[[FastAPI], AbstractAsyncContextManager[None]] | None = None,
    readiness: Sequence[ReadinessCheck] = (),
    advisory: Sequence[ReadinessCheck] = (),
    on_scrape: ScrapeHook | None = None,
    state: dict[str, Any] | None = None,
    settings: ServiceSettings | None = None,
    guard: Callable[..., Any] | None = None,
    uploads: Mapping[str, int] | None = None,
    extra_schemas: Sequence[type[BaseModel]] = (),
    unavailable: Sequence[type[Exception]] = (),
) -> FastAPI:
    """The app every service serves: its routers under /v1 plus /healthz, /readyz and /metrics.

    `advisory` checks are reported by /readyz but do not make it fail: a dependency whose outage the service
    survives (the agent API keeps answering status reads while vision is down) must not take it out of a load
    balancer. Every router's routes depend on `guard` (default: the service token; the agent passes its tenant
    check); the ops routes stay open for probes. Bodies are limited to `settings.max_body_kb` (`uploads`: larger
    limits for multipart uploads to those paths). `extra_schemas` are models a route documents by hand;
    `unavailable` are outage errors of a dependency, answered 503 with Retry-After.
    """
    settings = settings or ServiceSettings()
    app = FastAPI(
        title=f"TAB {service}",
        version=version,
        lifespan=lifespan,
        generate_unique_id_function=_operation_id,
        responses=ERROR_RESPONSES,
    )
    tokens = ServiceTokens.from_settings(settings)
    app.state.settings = settings
    app.state.service_tokens = tokens
    for key, value in (state or {}).items():
        setattr(app.state, key, value)
    install_error_handlers(app, unavailable)
    if guard is None:
        guard = service_token_guard(tokens)
        if not tokens.configured:
            log.warning("%s runs in OPEN MODE: TAB_SERVICE_TOKEN is unset, /v1 accepts any caller "
                        "(local development only; see docs/security.md)", service)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_kb << 10, uploads=uploads)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
                           allow_headers=["*"])

    @app.middleware("http")
    async def _context(request: Request, call_next: Callable[[Request], Awaitable[Response]]) -> Response:
        request_id = _request_id(request.headers.get(REQUEST_ID_HEADER))
        with bound_ids(request_id=request_id, job_id=request.headers.get(JOB_ID_HEADER)):
            start = time.perf_counter()
            response = await call_next(request)
            route = getattr(request.scope.get("route"), "path", "unmatched")
            level = logging.INFO if route.startswith("/v1") else logging.DEBUG
            log.log(level, "%s %s -> %d", request.method, route, response.status_code, extra={
                "service": service, "method": request.method, "route": route, "status": response.status_code,
                "duration_ms": round((time.perf_counter() - start) * 1000, 2)})
        response.headers[REQUEST_ID_HEADER] = request_id
        return response

    Instrumentator(should_group_status_codes=False).add(_http_metrics(service)).instrument(app)

    ops = APIRouter(tags=["ops"])

    @ops.get("/healthz", response_model=Health)
    async def healthz() -> Health:
        """The process is alive."""
        return Health(status="ok", service=service, version=version)

    @ops.get("/readyz", response_model=Health, responses={503: {"model": Health}})
    async def readyz(request: Request, response: Response) -> Health:
        """Every dependency (Redis, downstream services, models) is ready."""
        # Concurrently: one slow dependency must not push the answer past the orchestrator's probe timeout.
        results = await asyncio.gather(*(check(request.app) for check in (*readiness, *advisory)))
        checks = list(results)
        ok = all(c.ok for c in checks[: len(readiness)])
        if not ok:
            response.status_code = 503
        return Health(status="ok" if ok else "unavailable", service=service, version=version, checks=checks)

    @ops.get("/metrics", response_class=Response)
    async def metrics() -> Response:
        """Prometheus metrics of this process."""
        if on_scrape is not None:
            await on_scrape(app)
        return Response(generate_latest(), media_type=CONTENT_TYPE_LATEST)

    app.include_router(ops)
    for router in routers:
        app.include_router(router, dependencies=[Depends(guard)])
    if extra_schemas:
        _add_schemas(app, extra_schemas)
    return app


#: A caller's request id is kept when it is a plain token; anything else gets a fresh one (the id lands in every
#: log line, so a client must not be able to write arbitrary text there).
_REQUEST_ID = re.compile(r"[A-Za-z0-9._:-]{1,128}")


def _request_id(sent: str | None) -> str:
    return sent if sent is not None and _REQUEST_ID.fullmatch(sent) else uuid.uuid4().hex


def _http_metrics(service: str) -> Callable[[Info], None]:
    """The instrumentator's hook: count and time each request by route template (`unmatched` without one)."""

    def observe(info: Info) -> None:
        route = "unmatched" if info.modified_handler == "none" else info.modified_handler
        HTTP_REQUESTS.labels(service, info.method, route, info.modified_status).inc()
        HTTP_LATENCY.labels(service, info.method, route).observe(info.modified_duration)

    return observe


def _add_schemas(app: FastAPI, models: Sequence[type[BaseModel]]) -> None:
    """Put `models` into the OpenAPI components, so hand-written `$ref`s of a route resolve."""
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = generate()
            _, defs = models_json_schema([(m, "validation") for m in models],
                                         ref_template="#/components/schemas/{model}")
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for name, definition in defs.get("$defs", {}).items():
                components.setdefault(name, definition)
        return app.openapi_schema or {}

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented way to extend its schema



__all__ = ["HTTP_LATENCY", "HTTP_REQUESTS", "ReadinessCheck", "ScrapeHook", "build_app"]
