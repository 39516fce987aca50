"""One tool service's client: POST a contract model, parse the answer, retry on another replica when safe.

Two layers of resilience: the replica set skips replicas that failed or said 429, and tenacity retries a call
with exponential backoff and jitter. Idempotent calls retry on any transient failure; others only when the
request surely never ran (connection refused, 429). A 429 is back-pressure, not a failure: busy answers do not
use up the `attempts` budget, they are waited out (honouring Retry-After) for up to `busy_wait_s` in total, so
a saturated replica slows a job down instead of failing it.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import httpx
from pydantic import BaseModel, ValidationError
from tenacity import AsyncRetrying, RetryCallState, retry_if_exception, wait_exponential_jitter

from tab_agent.clients.replicas import Replica, ReplicaSet
from tab_agent.errors import ToolCallError
from tab_common.logging import JOB_ID_HEADER, REQUEST_ID_HEADER, current_request_id
from tab_schemas.endpoints import ENDPOINTS, Endpoint, Method

T = TypeVar("T", bound=BaseModel)
R = TypeVar("R", bound=BaseModel)


@dataclass(frozen=True)
class CallRecord:
    """What one logical call cost: HTTP attempts (retries on another replica or after backoff) and latency."""

    service: str
    path: str
    ok: bool
    status: int | None
    attempts: int
    latency_ms: float
    response: BaseModel | None


CallHook = Callable[[CallRecord], None]
AuthHeaders = Callable[[str | None], dict[str, str]]


def _retry_after(response: httpx.Response) -> float | None:
    try:
        return float(response.headers["Retry-After"])
    except (KeyError, ValueError):
        return None


def _error_from(service: str, path: str, response: httpx.Response) -> ToolCallError:
    """Parse the error envelope `{"error": {"code", "message"}}`; anything else becomes `http_<status>`."""
    try:
        body = response.json()["error"]
        return ToolCallError(service, path, response.status_code, str(body["code"]), str(body["message"]))
    except (ValueError, KeyError, TypeError):
        return ToolCallError(service, path, response.status_code, f"http_{response.status_code}", response.text[:200])


def _busy(err: BaseException | None) -> bool:
    return isinstance(err, ToolCallError) and err.status == 429


def _never_ran(err: BaseException) -> bool:
    return isinstance(err, ToolCallError) and (err.status == 429 or err.code == "unreachable")


def _transient(err: BaseException) -> bool:
    return isinstance(err, ToolCallError) and err.retryable


class ServiceClient:
    """Pooled client of one tool service over all its replicas."""

    def __init__(
        self, name: str, replicas: ReplicaSet, http: httpx.AsyncClient, *, attempts: int,
        busy_wait_s: float = 120.0, auth: AuthHeaders | None = None,
    ) -> None:
        self.name = name
        self.replicas = replicas
        self.http = http
        self.attempts = attempts
        self.auth = auth
        self.busy_wait_s = busy_wait_s
        #: The declared endpoints of this service by path: their method is the one the call uses.
        self.endpoints = {e.path: e for e in ENDPOINTS if e.service == name}

    def _stop(self) -> Callable[[RetryCallState], bool]:
        """Stop after `attempts` failures that were not 429, or once 429s have been waited on for `busy_wait_s`."""
        failures = 0

        def stop(state: RetryCallState) -> bool:
            nonlocal failures
            if _busy(state.outcome.exception() if state.outcome else None):
                return (state.seconds_since_start or 0.0) >= self.busy_wait_s
            failures += 1
            return failures >= self.attempts

        return stop

    async def send(
        self, endpoint: Endpoint[R, T], body: R, *, idempotent: bool = True, job_id: str | None = None,
        on_call: CallHook | None = None,
    ) -> T:
        """Call a declared endpoint of this service: its path, method and response model from the declaration."""
        if endpoint.service != self.name:
            raise ValueError(f"{endpoint.kind} is not an endpoint of {self.name}")
        return await self.call(endpoint.path, body, endpoint.response, idempotent=idempotent, job_id=job_id,
                               on_call=on_call)

    async def call(
        self,
        path: str,
        body: BaseModel,
        response: type[T],
        *,
        idempotent: bool = True,
        job_id: str | None = None,
        on_call: CallHook | None = None,
    ) -> T:
        """POST `body` to `path` and parse `response`; raises `ToolCallError` once retries are spent."""
        payload = body.model_dump_json().encode()
        headers = {"Content-Type": "application/json", **({JOB_ID_HEADER: job_id} if job_id else {})}
        if (request_id := current_request_id()) is not None:
            headers[REQUEST_ID_HEADER] = request_id
        if self.auth is not None:
            headers.update(self.auth(job_id))
        started = time.perf_counter()
        tries = 0
        last: Replica | None = None
        retrying = AsyncRetrying(
            stop=self._stop(),
            wait=wait_exponential_jitter(initial=0.05, max=2.0),
            retry=retry_if_exception(_transient if idempotent else _never_ran),
            reraise=True,
        )
        try:
            async for attempt in retrying:
                with attempt:
                    tries += 1
                    await self.replicas.refresh()
                    replica, wait = self.replicas.acquire(exclude=last)
                    last = replica
                    try:
                        if wait > 0:
                            await asyncio.sleep(min(wait, self.replicas.backoff_max_s))
                        result = await self._send(replica, self._method(path), path, payload, headers, response)
                    finally:
                        self.replicas.release(replica)
        except ToolCallError as err:
            self._record(on_call, path, False, err.status, tries, started, None)
            raise
        self._record(on_call, path, True, 200, tries, started, result)
        return result

    def _method(self, path: str) -> Method:
        """The declared method of `path` (POST, the tools' verb, for a path this service does not declare)."""
        endpoint = self.endpoints.get(path)
        return endpoint.method if endpoint is not None else "POST"

    async def _send(self, replica: Replica, method: Method, path: str, payload: bytes, headers: dict[str, str],
                    model: type[T]) -> T:
        try:
            answer = await self.http.request(method, replica.url + path, content=payload, headers=headers)
        except httpx.ConnectError as exc:
            self.replicas.mark_failed(replica)
            raise ToolCallError(self.name, path, None, "unreachable", str(exc) or type(exc).__name__) from exc
        except httpx.TransportError as exc:
            self.replicas.mark_failed(replica)
            raise ToolCallError(self.name, path, None, "transport_error", str(exc) or type(exc).__name__) from exc
        if answer.status_code == 429:
            self.replicas.mark_busy(replica, _retry_after(answer))
            raise _error_from(self.name, path, answer)
        if answer.status_code >= 500:
            self.replicas.mark_failed(replica)
            raise _error_from(self.name, path, answer)
        if answer.status_code >= 400:
            raise _error_from(self.name, path, answer)
        self.replicas.mark_ok(replica)
        try:
            return model.model_validate_json(answer.content)
        except ValidationError as exc:
            raise ToolCallError(self.name, path, answer.status_code, "invalid_response", str(exc)[:300]) from exc

    async def probe(self, path: str, timeout_s: float) -> list[tuple[str, bool, str]]:
        """GET `path` (e.g. /readyz) on every replica: (url, ok, detail)."""

        async def one(replica: Replica) -> tuple[str, bool, str]:
            try:
                answer = await self.http.get(replica.url + path, timeout=timeout_s)
                return replica.url, answer.status_code == 200, str(answer.status_code)
            except httpx.HTTPError as exc:
                return replica.url, False, type(exc).__name__

        return list(await asyncio.gather(*(one(r) for r in self.replicas.replicas)))

    def _record(
        self, hook: CallHook | None, path: str, ok: bool, status: int | None, tries: int, started: float,
        result: BaseModel | None,
    ) -> None:
        if hook is not None:
            latency = (time.perf_counter() - started) * 1000
            hook(CallRecord(self.name, path, ok, status, tries, latency, result))


__all__ = ["CallHook", "CallRecord", "ServiceClient"]
