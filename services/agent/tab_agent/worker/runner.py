"""The saq job function: run one grounding job through the pipeline and record how it ended.

Every outcome becomes exactly one terminal transition (or a requeue): a box -> succeeded; `PipelineFailure` ->
failed with its code; `JobCancelled` or the cancel flag -> cancelled; a tool outage -> retried, then failed
`tool_unavailable`; a timeout -> failed `timeout`; any other exception -> failed `internal_error`, and the
worker carries on. A heartbeat refreshes the saq job while the pipeline runs, so only a dead worker is swept.

Every change of the public state is one of `tab_agent.jobs.lifecycle`'s named moves (claim, finish, requeue),
made only while this attempt owns the job (`lifecycle.owns`); an attempt that was swept notices at its next
heartbeat and stops.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from saq import Job

from tab_agent.clients.tools import ToolClientPool
from tab_agent.config import Settings
from tab_agent.errors import JobCancelled, PipelineFailure, ToolCallError
from tab_agent.jobs import lifecycle
from tab_agent.jobs.store import JobStore
from tab_agent.metrics import observe_job
from tab_agent.pipeline.context import JobContext
from tab_agent.worker.context import WorkerJobContext
from tab_common.artifacts import atomic_write_bytes, job_ref
from tab_common.logging import bound_ids
from tab_schemas.agent import GroundRequest, GroundResult, JobStatus
from tab_schemas.common import ErrorBody

log = logging.getLogger(__name__)

Pipeline = Callable[[GroundRequest, JobContext], Awaitable[GroundResult]]


@dataclass
class WorkerState:
    """What every job of this worker shares, created once at startup."""

    settings: Settings
    store: JobStore
    pool: ToolClientPool
    pipeline: Pipeline


class RetryJob(Exception):
    """Hands the job back to saq for another attempt (its retry delay and backoff apply)."""


class JobTimedOut(Exception):
    """The pipeline ran past `job_timeout_s`."""


class Superseded(Exception):
    """This attempt was swept (its worker presumed dead) and the job now belongs to a later one."""


def load_pipeline(spec: str) -> Pipeline:
    """Import `module:function`; fails at worker start, not at the first job."""
    module_name, _, attr = spec.partition(":")
    pipeline: Pipeline = getattr(importlib.import_module(module_name), attr)
    return pipeline


async def run_job(ctx: dict[str, Any], *, job_id: str, request_id: str | None = None) -> str:
    """saq entry point (registered as `run_job`); returns the final public status.

    The job's log lines and tool calls carry its id and the request id of the POST that submitted it (a fresh
    one for a job enqueued without), so one id follows the job through every service.
    """
    with bound_ids(job_id=job_id, request_id=request_id or uuid.uuid4().hex):
        return await _run(ctx["tab"], ctx["job"], job_id)


async def _run(state: WorkerState, saq_job: Job, job_id: str) -> str:
    job = await lifecycle.claim(state.store, job_id, saq_job.attempts)
    if job is None:
        return "skipped"
    ctx = WorkerJobContext(job_id, state.settings.data_dir, state.store, state.pool)
    request = GroundRequest(scene_id=job.scene_id, query=job.query, options=job.options)
    started = time.perf_counter()
    done = _Finisher(state.store, ctx, saq_job, started, (job.started_at or job.created_at) - job.created_at)
    try:
        result = await _supervise(state, saq_job, ctx, request)
    except JobCancelled as exc:
        return await done.finish(JobStatus.cancelled, message=str(exc))
    except PipelineFailure as exc:
        return await done.fail(ErrorBody(code=exc.code, message=exc.message, details=exc.details))
    except ToolCallError as exc:
        details = {"service": exc.service, "path": exc.path, "status": exc.status, "code": exc.code}
        if exc.retryable and saq_job.retryable:
            await done.requeue(f"tool unavailable ({exc.service}{exc.path}); retrying")
            raise RetryJob(str(exc)) from exc
        code = "tool_unavailable" if exc.retryable else "tool_error"
        return await done.fail(ErrorBody(code=code, message=str(exc), details=details))
    except JobTimedOut as exc:
        return await done.fail(ErrorBody(code="timeout", message=str(exc)))
    except Superseded as exc:
        log.warning("attempt stopped: %s", exc)
        return "superseded"
    except asyncio.CancelledError:
        await asyncio.shield(done.requeue("worker stopping; job requeued"))
        raise
    except Exception as exc:
        log.exception("pipeline raised an unexpected error")
        return await done.fail(ErrorBody(code="internal_error", message=f"{type(exc).__name__}: {exc}"))
    result_path = state.settings.data_dir / job_ref(job_id, "result.json")
    atomic_write_bytes(result_path, result.model_dump_json(indent=2).encode())
    return await done.finish(JobStatus.succeeded, result=result, progress=1.0)


async def _supervise(state: WorkerState, saq_job: Job, ctx: WorkerJobContext, request: GroundRequest) -> GroundResult:
    """Await the pipeline while heartbeating and watching the cancel flag; enforce the job timeout."""
    task = asyncio.create_task(state.pipeline(request, ctx))
    interval = max(0.2, state.settings.heartbeat_s / 3)
    try:
        async with asyncio.timeout(state.settings.job_timeout_s) as deadline:
            while True:
                finished, _ = await asyncio.wait({task}, timeout=interval)
                if finished:
                    return task.result()
                if not await lifecycle.still_owns(state.store, ctx.job_id, saq_job.attempts):
                    raise Superseded(f"job {ctx.job_id} attempt {saq_job.attempts} was taken over")
                await saq_job.update()
                if await state.store.cancel_requested(ctx.job_id):
                    raise JobCancelled(f"job {ctx.job_id} was cancelled while running")
    except TimeoutError as exc:
        if deadline.expired():
            raise JobTimedOut(f"job ran past {state.settings.job_timeout_s} s") from exc
        raise
    finally:
        if not task.done():
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)


class _Finisher:
    """The terminal (or requeue) move of one attempt, with its timings and accounting."""

    def __init__(self, store: JobStore, ctx: WorkerJobContext, saq_job: Job, started: float, wait: Any) -> None:
        self.store = store
        self.ctx = ctx
        self.attempt = saq_job.attempts
        self.started = started
        self.queue_wait_s = round(wait.total_seconds(), 4)

    async def finish(self, target: JobStatus, *, message: str | None = None, **fields: Any) -> str:
        elapsed = time.perf_counter() - self.started
        timings = {**self.ctx.timings, "queue_wait": self.queue_wait_s, "total": round(elapsed, 4)}
        if "result" in fields:
            await self.ctx.emit("result", data=fields["result"].model_dump(mode="json"))
        if "error" in fields:
            await self.ctx.emit("error", message=fields["error"].message, data=fields["error"].model_dump())
        await lifecycle.finish(
            self.store, self.ctx.job_id, self.attempt, target, elapsed_s=elapsed, message=message, timings=timings,
            accounting=self.ctx.accounting, **fields,
        )
        observe_job(target.value, elapsed, timings)
        return target.value

    async def fail(self, error: ErrorBody) -> str:
        return await self.finish(JobStatus.failed, message=error.message, error=error)

    async def requeue(self, message: str) -> None:
        await lifecycle.requeue(
            self.store, self.ctx.job_id, self.attempt, message=message, elapsed_s=time.perf_counter() - self.started,
            accounting=self.ctx.accounting,
        )


__all__ = ["Pipeline", "RetryJob", "WorkerState", "load_pipeline", "run_job"]
