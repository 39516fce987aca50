"""Readiness of the agent API: Redis, and at least one ready replica of each tool service."""

from __future__ import annotations

from fastapi import FastAPI

from tab_common.app import ReadinessCheck
from tab_schemas.common import CheckResult


async def redis_ready(app: FastAPI) -> CheckResult:
    try:
        ok = await app.state.store.ping()
        return CheckResult(name="redis", ok=ok)
    except Exception as exc:  # redis-py raises its own hierarchy; readiness must answer, never crash
        return CheckResult(name="redis", ok=False, detail=type(exc).__name__)


def tool_ready(service: str) -> ReadinessCheck:
    async def check(app: FastAPI) -> CheckResult:
        probes = await app.state.tools.services[service].probe("/readyz", app.state.settings.readiness_timeout_s)
        ok = any(p[1] for p in probes)
        return CheckResult(name=service, ok=ok, detail=", ".join(f"{url}: {detail}" for url, _, detail in probes))

    return check


READINESS: tuple[ReadinessCheck, ...] = (redis_ready, tool_ready("vision"), tool_ready("geometry"), tool_ready("vlm"))

__all__ = ["READINESS"]
