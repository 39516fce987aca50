"""The blocking client: `Client` for scenes and jobs, `Job` to follow, wait for, cancel and download one job."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import httpx
from httpx_sse import connect_sse
from tenacity import Retrying

from tab_client import core
from tab_schemas.agent import TERMINAL_STATUSES, GroundOptions, JobArtifact, JobEvent, JobList, JobPublic, JobStatus
from tab_schemas.scene import SceneList, ScenePublic


class Client:
    """One connection pool to the agent API; every call retries transport failures and busy answers."""

    def __init__(
        self, base_url: str = core.DEFAULT_URL, *, timeout: float = 30.0, attempts: int = 5, max_reconnects: int = 10,
        reconnect_delay_s: float = 0.5, transport: httpx.BaseTransport | None = None,
        headers: Mapping[str, str] | None = None, api_key: str | None = None,
    ) -> None:
        """`api_key`: the bearer key of a secure-mode API (default: the `TAB_API_KEY` environment variable)."""
        self.settings = core.ClientSettings(base_url, timeout, attempts, max_reconnects, reconnect_delay_s)
        self.http = httpx.Client(base_url=self.settings.base_url, timeout=timeout, transport=transport,
                                 headers=core.request_headers(api_key, headers))

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    def request(self, method: str, url: str, *, retry: bool = True, **kwargs: Any) -> httpx.Response:
        """One API call, retried (when `retry`) on transport errors and 429/502/503/504; raises `ApiError`."""
        for attempt in Retrying(**core.retry_policy(self.settings.attempts if retry else 1)):
            with attempt:
                return core.check(self.http.request(method, url, **kwargs))
        raise AssertionError("tenacity reraises")

    # -- scenes ----------------------------------------------------------------------------------------------------

    def register_scene(
        self, source: str | Path | None = None, *, server_path: str | None = None, scene_id: str | None = None,
        max_frames: int | None = None,
    ) -> ScenePublic:
        """Register a local archive (.zip/.tar/.tar.gz) or folder (packed and uploaded), or, with `server_path`,
        a folder already under the server's data root."""
        if server_path is not None:
            body = core.scene_body(server_path, scene_id, max_frames)
            return ScenePublic.model_validate(self.request("POST", "/v1/scenes", json=body).json())
        if source is None:
            raise ValueError("give a local archive or folder, or server_path")
        path = Path(source)
        packed = None if core.is_archive(path) else core.pack_folder(path)
        try:
            with (packed or path).open("rb") as fh:
                # sent once: the file stream is consumed, and a second upload of the same id would be a 409
                response = self.request("POST", "/v1/scenes", retry=False,
                                        data=core.upload_form(scene_id or core.scene_id_of(path), max_frames),
                                        files={"archive": ((packed or path).name, fh)})
        finally:
            if packed is not None:
                packed.unlink(missing_ok=True)
        return ScenePublic.model_validate(response.json())

    def scenes(self) -> list[ScenePublic]:
        return SceneList.model_validate(self.request("GET", "/v1/scenes").json()).data

    def scene(self, scene_id: str) -> ScenePublic:
        return ScenePublic.model_validate(self.request("GET", f"/v1/scenes/{scene_id}").json())

    # -- jobs ------------------------------------------------------------------------------------------------------

    def ground(
        self, scene_id: str, query: str, options: GroundOptions | Mapping[str, Any] | None = None, *,
        object_id: str | None = None, ann_id: str | None = None,
    ) -> Job:
        """Submit a grounding job; retries carry one Idempotency-Key, so a lost answer never makes two jobs."""
        body = core.ground_body(scene_id, query, options, object_id, ann_id)
        accepted = self.request("POST", "/v1/ground", json=body, headers=core.idempotency_key()).json()
        return self.job(accepted["job_id"])

    def job(self, job_id: str) -> Job:
        return Job(self, JobPublic.model_validate(self.request("GET", f"/v1/jobs/{job_id}").json()))

    def jobs(self, *, status: JobStatus | str | None = None, limit: int = 20, cursor: str | None = None) -> JobList:
        params = core.jobs_params(status, limit, cursor)
        return JobList.model_validate(self.request("GET", "/v1/jobs", params=params).json())

    def viewer_url(self, job_id: str) -> str:
        return self.settings.viewer_url(job_id)


class Job:
    """A submitted job; `state` is its last known `JobPublic`."""

    def __init__(self, client: Client, state: JobPublic) -> None:
        self.client = client
        self.state = state
        self.job_id = state.job_id

    def __repr__(self) -> str:
        return f"Job({self.job_id!r}, {self.state.status.value})"

    def refresh(self) -> JobPublic:
        self.state = JobPublic.model_validate(self.client.request("GET", f"/v1/jobs/{self.job_id}").json())
        return self.state

    def events(self) -> Iterator[JobEvent]:
        """The job's events from the start to its terminal status event, each exactly once: a dropped connection
        is resumed with Last-Event-ID; `StreamLost` after `max_reconnects` failed tries in a row."""
        cursor = core.StreamCursor()
        url = f"/v1/jobs/{self.job_id}/events"
        while True:
            try:
                with connect_sse(self.client.http, "GET", url, headers=cursor.headers(),
                                 timeout=httpx.Timeout(30.0, read=90.0)) as source:
                    if not source.response.is_success:
                        source.response.read()
                        core.check(source.response)
                    for sse in source.iter_sse():
                        event = cursor.accept(sse)
                        if event is not None:
                            yield event
                        if cursor.done:
                            return
            except (httpx.TransportError, core.ApiError) as exc:
                if isinstance(exc, core.ApiError) and not core.retryable(exc):
                    raise
                self._backoff(cursor, exc)
                continue
            if self.refresh().status in TERMINAL_STATUSES:
                return
            self._backoff(cursor, None)

    def _backoff(self, cursor: core.StreamCursor, exc: BaseException | None) -> None:
        cursor.failures += 1
        if cursor.failures > self.client.settings.max_reconnects:
            raise core.StreamLost(f"event stream of job {self.job_id} lost") from exc
        time.sleep(self.client.settings.reconnect_delay_s * cursor.failures)

    def wait(self, on_event: Callable[[JobEvent], None] | None = None) -> JobPublic:
        """Follow the events to the end (polling, as Retry-After says, if the stream is lost); the final state."""
        try:
            for event in self.events():
                if on_event is not None:
                    on_event(event)
        except core.StreamLost:
            while self.refresh().status not in TERMINAL_STATUSES:
                time.sleep(1.0)
        return self.refresh()

    def cancel(self) -> JobPublic:
        self.state = JobPublic.model_validate(self.client.request("POST", f"/v1/jobs/{self.job_id}/cancel").json())
        return self.state

    def delete(self) -> None:
        self.client.request("DELETE", f"/v1/jobs/{self.job_id}")

    def artifacts(self) -> list[JobArtifact]:
        body = self.client.request("GET", f"/v1/jobs/{self.job_id}/artifacts").json()
        return [JobArtifact.model_validate(a) for a in body["data"]]

    def download(self, name: str, dest: str | Path = ".") -> Path:
        """Save an export (`target.ply`, `box.ply`, `scanrefer.json`), a result artifact (`box_views`, `trace`)
        or any listed artifact to `dest` (a file, or a folder to put it in); returns the file written."""
        if self.state.result is None and name in core.EXPORT_NAMES:
            self.refresh()
        url = core.download_url(self.state, name)
        path = core.download_target(url, dest)
        for attempt in Retrying(**core.retry_policy(self.client.settings.attempts)):
            with attempt, self.client.http.stream("GET", url) as response:
                if not response.is_success:
                    response.read()
                    core.check(response)
                with path.open("wb") as out:
                    for chunk in response.iter_bytes():
                        out.write(chunk)
        return path


__all__ = ["Client", "Job"]
