"""The three tool-service clients of a process, and their per-job view (job id header, accounting hook)."""

from __future__ import annotations

from typing import TypeVar

import httpx
from pydantic import BaseModel

from tab_agent.clients.http import CallHook, ServiceClient
from tab_agent.clients.replicas import ReplicaSet, system_resolver
from tab_agent.config import Settings
from tab_common.auth import ServiceTokens
from tab_common.grants import GRANT_HEADER, grant_keys, issue_grant

T = TypeVar("T", bound=BaseModel)


class ToolClientPool:
    """One pooled httpx client shared by the vision, geometry and vlm-proxy clients of a process."""

    def __init__(self, settings: Settings, transport: httpx.AsyncBaseTransport | None = None) -> None:
        timeout = httpx.Timeout(settings.tool_timeout_s, connect=settings.tool_connect_timeout_s)
        limits = httpx.Limits(max_connections=settings.tool_max_connections * 3, max_keepalive_connections=32)
        self.http = httpx.AsyncClient(timeout=timeout, limits=limits, transport=transport)
        self.tokens = ServiceTokens.from_settings(settings)
        self.data_root = settings.data_dir
        services = {"vision": settings.vision_urls, "geometry": settings.geometry_urls, "vlm": settings.vlm_urls}
        self.services = {
            name: ServiceClient(
                name,
                ReplicaSet(
                    urls,
                    backoff_s=settings.replica_backoff_s,
                    backoff_max_s=settings.replica_backoff_max_s,
                    resolver=system_resolver if settings.resolve_replicas else None,
                    resolve_every_s=settings.resolve_interval_s,
                ),
                self.http,
                attempts=settings.tool_attempts,
                busy_wait_s=settings.tool_busy_wait_s,
                auth=self.auth_headers,
            )
            for name, urls in services.items()
        }

    def auth_headers(self, job_id: str | None) -> dict[str, str]:
        """The service token, and for a job's calls the grant to write under `jobs/<job_id>/`."""
        headers = self.tokens.headers()
        if job_id:
            headers[GRANT_HEADER] = issue_grant(grant_keys(self.data_root, self.tokens)[0], job_id)
        return headers

    def bind(self, job_id: str, on_call: CallHook | None = None) -> BoundToolClients:
        return BoundToolClients(self, job_id, on_call)

    async def aclose(self) -> None:
        await self.http.aclose()


class BoundServiceClient:
    """`ToolServiceClient` (pipeline/context.py) of one service for one job."""

    def __init__(self, client: ServiceClient, job_id: str, on_call: CallHook | None) -> None:
        self.name = client.name
        self._client = client
        self._job_id = job_id
        self._on_call = on_call

    async def call(self, path: str, body: BaseModel, response: type[T], *, idempotent: bool = True,
                   on_call: CallHook | None = None) -> T:
        return await self._client.call(
            path, body, response, idempotent=idempotent, job_id=self._job_id, on_call=on_call or self._on_call
        )


class BoundToolClients:
    """`ToolClients` (pipeline/context.py): every call carries X-Job-Id; the caller's hook learns its attempts."""

    def __init__(self, pool: ToolClientPool, job_id: str, on_call: CallHook | None) -> None:
        self.vision = BoundServiceClient(pool.services["vision"], job_id, on_call)
        self.geometry = BoundServiceClient(pool.services["geometry"], job_id, on_call)
        self.vlm = BoundServiceClient(pool.services["vlm"], job_id, on_call)


__all__ = ["BoundServiceClient", "BoundToolClients", "ToolClientPool"]
