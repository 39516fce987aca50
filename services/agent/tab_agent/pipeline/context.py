"""What the pipeline needs from the job that runs it: the `JobContext` protocol, the tool clients' protocol, and
the errors that cross the seam.

The worker builds a `JobContext` for each job (event publishing, cancellation, HTTP clients of the tool
services; `tab_agent.worker.context.WorkerJobContext`) and awaits `tab_agent.pipeline.run_grounding(request,
ctx)`; the pipeline never touches Redis.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

from pydantic import BaseModel

from tab_schemas.common import ModelAccounting

if TYPE_CHECKING:
    from tab_schemas.agent import JobAccounting

T = TypeVar("T", bound=BaseModel)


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


@runtime_checkable
class ModelAnswer(Protocol):
    """A tool service's answer that ran a model: every vision and vlm response model declares what its model
    calls cost, and the `Meter` adds it to the job's accounting (geometry and marks answers carry none)."""

    accounting: ModelAccounting


class ToolServiceClient(Protocol):
    """A pooled, retrying HTTP client of one tool service (spread over its replicas)."""

    name: str

    async def call(self, path: str, body: BaseModel, response: type[T], *, idempotent: bool = True,
                   on_call: CallHook | None = None) -> T:
        """POST `body` to `path` (e.g. '/v1/segment') and parse the answer; raises `ToolCallError`.

        `on_call`, when given, learns how the call went (attempts included) once it is answered or given up.
        """
        ...


class ToolClients(Protocol):
    vision: ToolServiceClient
    geometry: ToolServiceClient
    vlm: ToolServiceClient


class JobContext(Protocol):
    """What a running job may do besides calling tools."""

    job_id: str
    data_root: Path
    clients: ToolClients

    async def emit(
        self, type: str, *, stage: str | None = None, message: str | None = None, data: dict[str, Any] | None = None
    ) -> None:
        """Append an event to the job's stream (SSE)."""
        ...

    async def set_stage(self, stage: str, progress: float) -> None:
        """Record the current stage and overall progress (0..1) in the job's state."""
        ...

    async def check_cancelled(self) -> None:
        """Raise `JobCancelled` if the job was cancelled; call between model rounds."""
        ...

    async def report(self, accounting: JobAccounting, timings: dict[str, float]) -> None:
        """Persist the job's accounting and stage timings so far (the pipeline's `Meter` is their only source),
        so that GET /v1/jobs/{id} shows them live while the job runs."""
        ...


class ToolCallError(Exception):
    """A tool service answered an error envelope or could not be reached after retries."""

    def __init__(self, service: str, path: str, status: int | None, code: str, message: str) -> None:
        super().__init__(f"{service}{path}: {status} {code}: {message}")
        self.service = service
        self.path = path
        self.status = status
        self.code = code
        self.message = message

    @property
    def retryable(self) -> bool:
        return self.status is None or self.status in (429, 502, 503, 504)


class JobCancelled(Exception):
    """The job was cancelled through the API while it ran."""


class PipelineFailure(Exception):
    """The method could not produce a box; `code` is the job's machine-readable failure reason."""

    def __init__(self, code: str, message: str, details: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.details = details


__all__ = [
    "CallHook",
    "CallRecord",
    "JobCancelled",
    "JobContext",
    "ModelAnswer",
    "PipelineFailure",
    "ToolCallError",
    "ToolClients",
    "ToolServiceClient",
]
