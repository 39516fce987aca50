"""The asyncio client: `AsyncClient` and `AsyncJob`, the same calls as `tab_client.sync`, awaited."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable, Mapping
from pathlib import Path
from typing import Any

import httpx
from httpx_sse import aconnect_sse
from tenacity import AsyncRetrying

from tab_client import core
from tab_schemas.agent import TERMINAL_STATUSES, GroundOptions, JobArtifact, JobEvent, JobList, JobPublic, JobStatus
from tab_schemas.scene import SceneList, ScenePublic


class AsyncClient:
    """One async connection pool to the agent API; every call retries transport failures and busy answers."""

    def __init__(
        self, base_url: str = core.DEFAULT_URL, *, timeout: float = 30.0, attempts: int = 5, max_reconnects: int = 10,
        reconnect_delay_s: float = 0.5, transport: httpx.AsyncBaseTransport | None = None,
        headers: Mapping[str, str] | None = None, api_key: str | None = None,
    ) -> None:
        """`api_key`: the bearer key of a secure-mode API (default: the `TAB_API_KEY` environment variable)."""
        self.settings = core.ClientSettings(base_url, timeout, attempts, max_reconnects, reconnect_delay_s)
        self.http = httpx.AsyncClient(base_url=self.settings.base_url, timeout=timeout, transport=transport,
                                      headers=core.request_headers(api_key, headers))

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self.http.aclose()

    async def request(self, method: str, url: str, *, retry: bool = True, **kwargs: Any) -> httpx.Response:
        """One API call, retried (when `retry`) on transport errors and 429/502/503/504; raises `ApiError`."""
        async for attempt in AsyncRetrying(**core.retry_policy(self.settings.attempts if retry else 1)):
            with attempt:
                return core.check(await self.http.request(method, url, **kwargs))
        raise AssertionError("tenacity reraises")

    async def register_scene(
        self, source: str | Path | None = None, *, server_path: str | None = None, scene_id: str | None = None,
        max_frames: int | None = None,
    ) -> ScenePublic:
        """As `Client.register_scene`: a local archive or folder (uploaded), or `server_path` on the server."""
        if server_path is not None:
            body = core.scene_body(server_path, scene_id, max_frames)
            return ScenePublic.model_validate((await self.request("POST", "/v1/scenes", json=body)).json())
        if source is None:
            raise ValueError("give a local archive or folder, or server_path")
        path = Path(source)
        packed = None if core.is_archive(path) else await asyncio.to_thread(core.pack_folder, path)
        try:
            content = await asyncio.to_thread((packed or path).read_bytes)
            response = await self.request("POST", "/v1/scenes", retry=False,
                                          data=core.upload_form(scene_id or core.scene_id_of(path), max_frames),
                                          files={"archive": ((packed or path).name, content)})
        finally:
            if packed is not None:
                packed.unlink(missing_ok=True)
        return ScenePublic.model_validate(response.json())

    async def scenes(self) -> list[ScenePublic]:
        return SceneList.model_validate((await self.request("GET", "/v1/scenes")).json()).data

    async def ground(
        self, scene_id: str, query: str, options: GroundOptions | Mapping[str, Any] | None = None, *,
        object_id: str | None = None, ann_id: str | None = None,
    ) -> AsyncJob:
        """Submit a grounding job; retries carry one Idempotency-Key, so a lost answer never makes two jobs."""
        body = core.ground_body(scene_id, query, options, object_id, ann_id)
        accepted = (await self.request("POST", "/v1/ground", json=body, headers=core.idempotency_key())).json()
        return await self.job(accepted["job_id"])

    async def job(self, job_id: str) -> AsyncJob:
        return AsyncJob(self, JobPublic.model_validate((await self.request("GET", f"/v1/jobs/{job_id}")).json()))

    async def jobs(self, *, status: JobStatus | str | None = None, limit: int = 20,
                   cursor: str | None = None) -> JobList:
        params = core.jobs_params(status, limit, cursor)
        return JobList.model_validate((await self.request("GET", "/v1/jobs", params=params)).json())


class AsyncJob:
    """A submitted job; `state` is its last known `JobPublic`."""

    def __init__(self, client: AsyncClient, state: JobPublic) -> None:
        self.client = client
        self.state = state
        self.job_id = state.job_id

    async def refresh(self) -> JobPublic:
        answer = await self.client.request("GET", f"/v1/jobs/{self.job_id}")
        self.state = JobPublic.model_validate(answer.json())
        return self.state

    async def events(self) -> AsyncIterator[JobEvent]:
        """As `Job.events`: every event once, resumed with Last-Event-ID after a dropped connection."""
        cursor = core.StreamCursor()
        url = f"/v1/jobs/{self.job_id}/events"
        while True:
            try:
                async with aconnect_sse(self.client.http, "GET", url, headers=cursor.headers(),
                                        timeout=httpx.Timeout(30.0, read=90.0)) as source:
                    if not source.response.is_success:
                        await source.response.aread()
                        core.check(source.response)
                    async for sse in source.aiter_sse():
                        event = cursor.accept(sse)
                        if event is not None:
                            yield event
                        if cursor.done:
                            return
            except (httpx.TransportError, core.ApiError) as exc:
                if isinstance(exc, core.ApiError) and not core.retryable(exc):
                    raise
                await self._backoff(cursor, exc)
                continue
            if (await self.refresh()).status in TERMINAL_STATUSES:
                return
            await self._backoff(cursor, None)

    async def _backoff(self, cursor: core.StreamCursor, exc: BaseException | None) -> None:
        cursor.failures += 1
        if cursor.failures > self.client.settings.max_reconnects:
            raise core.StreamLost(f"event stream of job {self.job_id} lost") from exc
        await asyncio.sleep(self.client.settings.reconnect_delay_s * cursor.failures)

    async def wait(self, on_event: Callable[[JobEvent], None] | None = None) -> JobPublic:
        """Follow the events to the end (polling if the stream is lost); the final state."""
        try:
            async for event in self.events():
                if on_event is not None:
                    on_event(event)
        except core.StreamLost:
            while (await self.refresh()).status not in TERMINAL_STATUSES:
                await asyncio.sleep(1.0)
        return await self.refresh()

    async def cancel(self) -> JobPublic:
        answer = await self.client.request("POST", f"/v1/jobs/{self.job_id}/cancel")
        self.state = JobPublic.model_validate(answer.json())
        return self.state

    async def delete(self) -> None:
        await self.client.request("DELETE", f"/v1/jobs/{self.job_id}")

    async def artifacts(self) -> list[JobArtifact]:
        body = (await self.client.request("GET", f"/v1/jobs/{self.job_id}/artifacts")).json()
        return [JobArtifact.model_validate(a) for a in body["data"]]

    async def download(self, name: str, dest: str | Path = ".") -> Path:
        """As `Job.download`: an export, a result artifact or a listed file, saved to `dest`."""
        if self.state.result is None and name in core.EXPORT_NAMES:
            await self.refresh()
        url = core.download_url(self.state, name)
        path = core.download_target(url, dest)
        content = (await self.client.request("GET", url)).content
        await asyncio.to_thread(path.write_bytes, content)
        return path


__all__ = ["AsyncClient", "AsyncJob"]
