"""What the sync and async clients share: errors, the retry policy, request bodies, download targets and the
SSE bookkeeping (Last-Event-ID, terminal event). Only I/O differs between `sync` and `aio`."""

from __future__ import annotations

import os
import tarfile
import tempfile
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
from httpx_sse import ServerSentEvent
from tenacity import retry_if_exception, stop_after_attempt, wait_exponential

from tab_schemas.agent import GroundOptions, GroundRequest, JobEvent, JobPublic

DEFAULT_URL = os.environ.get("TAB_URL", "http://127.0.0.1:8000")
#: Statuses worth another try: the server or a proxy in front of it is busy or restarting.
RETRY_STATUSES = frozenset({429, 502, 503, 504})
ARCHIVE_SUFFIXES = (".zip", ".tar", ".tar.gz", ".tgz")
EXPORT_NAMES = ("target.ply", "box.ply", "scanrefer.json")


class ApiError(Exception):
    """An error envelope from the API (`{"error": {"code", "message", "details"}}`), or a non-JSON failure."""

    def __init__(self, status: int, code: str, message: str, details: dict[str, Any] | None = None) -> None:
        super().__init__(f"{status} {code}: {message}")
        self.status = status
        self.code = code
        self.message = message
        self.details = details or {}

    def as_dict(self) -> dict[str, Any]:
        return {"error": {"code": self.code, "message": self.message, "details": self.details},
                "status": self.status}


class StreamLost(Exception):
    """The event stream could not be resumed after `max_reconnects` tries in a row."""


@dataclass
class ClientSettings:
    """How a client (sync or async) talks to the API: where, how often it retries, how it resumes streams."""

    base_url: str = DEFAULT_URL
    timeout: float = 30.0
    attempts: int = 5
    max_reconnects: int = 10
    reconnect_delay_s: float = 0.5

    def __post_init__(self) -> None:
        self.base_url = self.base_url.rstrip("/")

    def viewer_url(self, job_id: str) -> str:
        return f"{self.base_url}/viewer/jobs/{job_id}"


def request_headers(api_key: str | None, headers: Mapping[str, str] | None) -> dict[str, str]:
    """Headers every call sends: `headers` plus `Authorization: Bearer` with `api_key`, else `TAB_API_KEY`.

    Read when a client is made (not at import), so a key exported later or rotated between runs is used; an
    empty key means none (an open-mode API).
    """
    key = api_key if api_key is not None else os.environ.get("TAB_API_KEY")
    merged = dict(headers or {})
    if key and key.strip():
        merged["Authorization"] = f"Bearer {key.strip()}"
    return merged


def scene_body(server_path: str, scene_id: str | None, max_frames: int | None) -> dict[str, Any]:
    """JSON registration of a folder already under the server's data root."""
    return {"path": server_path, "scene_id": scene_id, "max_frames": max_frames}


def check(response: httpx.Response) -> httpx.Response:
    """The response, or `ApiError` from its envelope."""
    if response.is_success:
        return response
    try:
        body = response.json()["error"]
        raise ApiError(response.status_code, str(body["code"]), str(body["message"]), body.get("details"))
    except (ValueError, KeyError, TypeError):
        raise ApiError(response.status_code, "http_error", response.text[:200] or response.reason_phrase) from None


def retryable(exc: BaseException) -> bool:
    """Transport failures and busy statuses are retried; every other error is the caller's to see."""
    if isinstance(exc, ApiError):
        return exc.status in RETRY_STATUSES
    return isinstance(exc, httpx.TransportError)


def retry_policy(attempts: int) -> dict[str, Any]:
    """tenacity arguments shared by both clients (`Retrying(**...)`, `AsyncRetrying(**...)`)."""
    return {"retry": retry_if_exception(retryable), "stop": stop_after_attempt(attempts),
            "wait": wait_exponential(multiplier=0.2, max=5), "reraise": True}


def ground_body(scene_id: str, query: str, options: GroundOptions | Mapping[str, Any] | None,
                object_id: str | None, ann_id: str | None) -> dict[str, Any]:
    """The request, validated here so a typo in an option fails before anything is sent."""
    opts = options if isinstance(options, GroundOptions) else GroundOptions.model_validate(dict(options or {}))
    request = GroundRequest(scene_id=scene_id, query=query, options=opts, object_id=object_id, ann_id=ann_id)
    return request.model_dump(mode="json", exclude_none=True)


def jobs_params(status: object | None, limit: int, cursor: str | None) -> dict[str, str | int]:
    return {"limit": limit, **({"status": str(status)} if status else {}), **({"cursor": cursor} if cursor else {})}


def idempotency_key() -> dict[str, str]:
    """A fresh key per logical submission; every retry of that submission sends the same one."""
    return {"Idempotency-Key": f"tab-client-{uuid.uuid4().hex}"}


def is_archive(path: Path) -> bool:
    return path.is_file() and path.name.lower().endswith(ARCHIVE_SUFFIXES)


def scene_id_of(path: Path) -> str:
    """Default scene id: the folder's or the archive's name without its archive suffix."""
    name = path.resolve().name
    for suffix in sorted(ARCHIVE_SUFFIXES, key=len, reverse=True):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return name


def pack_folder(folder: Path) -> Path:
    """A temporary .tar.gz of a local scan folder, for upload (the caller deletes it)."""
    fd, name = tempfile.mkstemp(prefix="tab-scene-", suffix=".tar.gz")
    os.close(fd)
    with tarfile.open(name, "w:gz") as tar:
        tar.add(folder, arcname=folder.resolve().name)
    return Path(name)


def upload_form(scene_id: str, max_frames: int | None) -> dict[str, str]:
    return {"scene_id": scene_id, **({"max_frames": str(max_frames)} if max_frames else {})}


def download_url(job: JobPublic, name: str) -> str:
    """An export (`target.ply`, `box.ply`, `scanrefer.json`), a result artifact key (`box_views`, `trace`) or
    any file name from the job's artifact list."""
    links = job.links
    assert links is not None, "job answers of the API always carry links"
    if name in links.exports:
        return links.exports[name]
    if name in links.result_artifacts:
        return links.result_artifacts[name]
    return f"{links.artifacts}/{name}"


def download_target(url: str, dest: str | Path) -> Path:
    """`dest` itself, or the URL's file name inside `dest` when that is a folder (or ends in '/')."""
    path = Path(dest)
    if path.is_dir() or str(dest).endswith(("/", os.sep)):
        path.mkdir(parents=True, exist_ok=True)
        path = path / url.rstrip("/").rsplit("/", 1)[-1]
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


@dataclass
class StreamCursor:
    """Where a followed event stream stands: the last event id seen, and whether the terminal event came."""

    last_id: str | None = None
    done: bool = False
    failures: int = 0

    def headers(self) -> dict[str, str]:
        return {"Accept": "text/event-stream", **({"Last-Event-ID": self.last_id} if self.last_id else {})}

    def accept(self, sse: ServerSentEvent) -> JobEvent | None:
        """The event (None for a keep-alive); marks the cursor done at the terminal event."""
        if not sse.data:
            return None
        event = JobEvent.model_validate_json(sse.data)
        if sse.id:
            self.last_id = sse.id
        self.failures = 0
        if event.type == "status" and event.data.get("terminal"):
            self.done = True
        return event


__all__ = [
    "DEFAULT_URL",
    "EXPORT_NAMES",
    "ApiError",
    "ClientSettings",
    "StreamCursor",
    "StreamLost",
    "check",
    "download_target",
    "download_url",
    "ground_body",
    "idempotency_key",
    "is_archive",
    "jobs_params",
    "pack_folder",
    "retry_policy",
    "retryable",
    "scene_body",
    "scene_id_of",
    "upload_form",
]
