"""The job's one accountant: every tool-service call goes through `Meter.call` (cancellation check, accounting,
critical path), and the Meter alone reports what the job cost through `JobContext.report`.

Putting the cancellation check here (before each model request) is what makes a cancelled job stop its model
calls within one round, whatever tool or planner is running. The meaning of every figure is documented on
`tab_schemas.agent.JobAccounting`.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import time
from collections import Counter
from collections.abc import Coroutine, Iterator
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from pydantic import BaseModel

from tab_agent.pipeline.context import CallRecord, JobContext, ModelAnswer, ToolClients, ToolServiceClient
from tab_agent.pipeline.endpoints import VLM_CHAT
from tab_schemas import endpoints
from tab_schemas.agent import JobAccounting

T = TypeVar("T", bound=BaseModel)
R = TypeVar("R")
Service = Literal["vision", "geometry", "vlm"]

#: Calls that run a model (count towards critical-path rounds); marks rendering and geometry do not.
_MODEL_PATHS = frozenset(e.path for e in endpoints.ENDPOINTS if e.runs_model)

#: Seconds between two live reports during a stage (every tool step also reports when it ends).
REPORT_INTERVAL_S = 0.5


@dataclass
class _Round:
    """Concurrent model calls of one round: the round costs its longest call on the critical path."""

    longest_s: float = 0.0
    model_requests: int = 0


_round: ContextVar[_Round | None] = ContextVar("tab_pipeline_round", default=None)


def endpoint_kind(service: Service, path: str) -> str:
    """'vlm.score', 'vision.segment-points': the key of `JobAccounting.by_kind`."""
    return f"{service}.{path.rsplit('/', 1)[-1]}"


def _client(clients: ToolClients, service: Service) -> ToolServiceClient:
    return {"vision": clients.vision, "geometry": clients.geometry, "vlm": clients.vlm}[service]


class Meter:
    """Sums what a job's calls cost; one instance per job."""

    def __init__(self, ctx: JobContext) -> None:
        self.ctx = ctx
        self.accounting = JobAccounting()
        self.timings: dict[str, float] = {}
        self._reported = 0.0
        #: Requests sent per path, answered or not (what a prefetch checks to keep out of a prompt's way).
        self.sent: Counter[str] = Counter()

    async def call(self, service: Service, path: str, body: BaseModel, response: type[T]) -> T:
        """Check cancellation, call `service` and account for the answer (and for HTTP retries, failed or not)."""
        await self.ctx.check_cancelled()
        self.sent[path] += 1
        client = _client(self.ctx.clients, service)
        start = time.perf_counter()
        out = await client.call(path, body, response, on_call=self._on_http)
        self._account(service, path, out, time.perf_counter() - start)
        if time.monotonic() - self._reported >= REPORT_INTERVAL_S:
            await self.report()
        return out

    def _on_http(self, record: CallRecord) -> None:
        self.accounting.http_retries += max(0, record.attempts - 1)

    def _account(self, service: Service, path: str, out: BaseModel, wall_s: float) -> None:
        acc = self.accounting
        kind = endpoint_kind(service, path)
        usage = out.accounting if isinstance(out, ModelAnswer) else None
        acc.requests_by_kind[kind] = acc.requests_by_kind.get(kind, 0) + 1
        calls = usage.model_calls if usage is not None and path in _MODEL_PATHS else 1
        acc.by_kind[kind] = acc.by_kind.get(kind, 0) + calls
        if service == "geometry":
            acc.geometry_calls += 1
        elif usage is not None:
            if path == VLM_CHAT:
                acc.planner_calls += usage.model_calls
            if service == "vlm":
                acc.vlm = acc.vlm + usage
            else:
                acc.vision = acc.vision + usage
            acc.parse_retries += usage.retries
        if path in _MODEL_PATHS and usage is not None and usage.model_calls > 0:
            # a batched request's model calls overlap: on the critical path it costs at most its wall time
            busy = usage.latency_ms / 1000.0
            acc.model_busy_s = round(acc.model_busy_s + busy, 4)
            self._on_critical_path(min(busy, wall_s))

    def _on_critical_path(self, seconds: float) -> None:
        """A request that ran a model: its own round outside `round()`, else part of the enclosing one."""
        current = _round.get()
        if current is None:
            self.accounting.critical_path_rounds += 1
            self.accounting.critical_path_s = round(self.accounting.critical_path_s + seconds, 4)
        else:
            current.model_requests += 1
            current.longest_s = max(current.longest_s, seconds)

    @contextlib.contextmanager
    def round(self) -> Iterator[None]:
        """Model calls started inside (concurrently, e.g. by `asyncio.gather`) count as one sequential round,
        costing the longest of them on the critical path."""
        if _round.get() is not None:
            yield
            return
        current = _Round()
        token = _round.set(current)
        try:
            yield
        finally:
            _round.reset(token)
            self.accounting.critical_path_rounds += 1 if current.model_requests else 0
            self.accounting.critical_path_s = round(self.accounting.critical_path_s + current.longest_s, 4)

    def background(self, work: Coroutine[Any, Any, R]) -> asyncio.Task[R]:
        """`work` as a task outside the caller's round, started now and read later by the tool that needs it: its
        model calls count as rounds of their own on the critical path (no credit for the overlap, which keeps the
        figure conservative). A failure is raised where the task is awaited, or dropped with the job (no 'never
        retrieved' warning)."""
        context = contextvars.copy_context()
        context.run(_round.set, None)
        task = asyncio.get_running_loop().create_task(work, context=context)
        task.add_done_callback(lambda t: t.cancelled() or t.exception())
        return task

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Add the wall time spent inside to `timings[name]`."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = round(self.timings.get(name, 0.0) + time.perf_counter() - start, 4)

    async def report(self) -> None:
        """Hand the accounting and timings so far to the job context (the live view)."""
        self._reported = time.monotonic()
        await self.ctx.report(self.accounting.model_copy(deep=True), dict(self.timings))


__all__ = ["REPORT_INTERVAL_S", "Meter", "endpoint_kind"]
