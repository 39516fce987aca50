"""What the pipeline needs from the job that runs it: the `JobContext` protocol, the tool clients' protocol, and
the errors that cross the seam.

The worker builds a `JobContext` for each job (event publishing, cancellation, HTTP clients of the tool
services; `tab_agent.worker.context.WorkerJobContext`) and awaits `tab_agent.pipeline.run_grounding(request,
ctx)`; the pipeline never touches Redis. The errors are `tab_agent.errors`'s and the call records the clients'
(`tab_agent.clients.http`), re-exported here for the pipeline's modules.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

from pydantic import BaseModel

from tab_agent.clients.http import CallHook, CallRecord
from tab_agent.errors import JobCancelled, PipelineFailure, ToolCallError
from tab_schemas.common import ModelAccounting

if TYPE_CHECKING:
    from tab_schemas.agent import JobAccounting

T = TypeVar("T", bound=BaseModel)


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
