"""The saq job function: run one grounding job through the pipeline and record how it ended.

Every outcome becomes exactly one terminal transition (or a requeue): a box -> succeeded; `PipelineFailure` ->
failed with its code; `JobCancelled` or the cancel flag -> cancelled; a tool outage -> retried, then failed
`tool_unavailable`; a timeout -> failed `timeout`; any other exception -> failed `internal_error`, and the
worker carries on. A heartbeat refreshes the saq job while the pipeline runs, so only a dead worker is swept.

Each attempt writes the public state only while it is the job's current attempt (`attempts` in the state
equals its saq attempt), so an attempt whose worker was presumed dead and swept can never end, or requeue, the
attempt that replaced it; it notices at its next heartbeat and stops.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from saq import Job

from tab_agent.clients.tools import ToolClientPool
from tab_agent.config import Settings
from tab_agent.jobs.states import IllegalTransition
from tab_agent.jobs.store import JobNotFound, JobStore
from tab_agent.jobs.translog import log_transition
from tab_agent.metrics import observe_job
from tab_agent.pipeline.context import JobCancelled, JobContext, PipelineFailure, ToolCallError
from tab_agent.worker.context import WorkerJobContext
from tab_common.artifacts import atomic_write_bytes
from tab_common.logging import job_id_var
from tab_schemas.agent import GroundRequest, GroundResult, JobPublic, JobStatus
from tab_schemas.common import ErrorBody

log = logging.getLogger(__name__)

Pipeline = Callable[[GroundRequest, JobContext], Awaitable[GroundResult]]
RUNNING = frozenset({JobStatus.running})
CLAIMABLE = frozenset({JobStatus.queued, JobStatus.running})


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


async def run_job(ctx: dict[str, Any], *, job_id: str) -> str:
    """saq entry point (registered as `run_job`); returns the final public status."""
    token = job_id_var.set(job_id)
    try:
        return await _run(ctx["tab"], ctx["job"], job_id)
    finally:
        job_id_var.reset(token)


def claimable(attempt: int) -> Callable[[JobPublic], bool]:
    """Queued, or still `running` for an earlier attempt whose loss the sweeper could not record."""

    def check(job: JobPublic) -> bool:
        return job.status == JobStatus.queued or job.attempts < attempt

    return check


def owned_by(attempt: int) -> Callable[[JobPublic], bool]:
    def check(job: JobPublic) -> bool:
        return job.attempts == attempt

    return check


async def _run(state: WorkerState, saq_job: Job, job_id: str) -> str:
    try:
        job = await state.store.transition(
            job_id, JobStatus.running, expect=CLAIMABLE, where=claimable(saq_job.attempts),
            attempts=saq_job.attempts, started_at=datetime.now(UTC), stage=None, progress=0.0, error=None,
        )
    except (IllegalTransition, JobNotFound) as exc:
        log.info("job not run: %s", exc)
        return "skipped"
    log_transition(job_id, JobStatus.running, attempt=saq_job.attempts)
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
    atomic_write_bytes(
        state.settings.data_dir / "jobs" / job_id / "result.json", result.model_dump_json(indent=2).encode()
    )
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
                current = await state.store.get(ctx.job_id)
                if current.status != JobStatus.running or current.attempts != saq_job.attempts:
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
    """The terminal (or requeue) transition of one attempt, with timings, accounting and its log line."""

    def __init__(self, store: JobStore, ctx: WorkerJobContext, saq_job: Job, started: float, wait: Any) -> None:
        self.store = store
        self.ctx = ctx
        self.saq_job = saq_job
        self.started = started
        self.queue_wait_s = round(wait.total_seconds(), 4)

    async def finish(self, target: JobStatus, *, message: str | None = None, **fields: Any) -> str:
        elapsed = time.perf_counter() - self.started
        timings = {**self.ctx.timings, "queue_wait": self.queue_wait_s, "total": round(elapsed, 4)}
        if "result" in fields:
            await self.ctx.emit("result", data=fields["result"].model_dump(mode="json"))
        if "error" in fields:
            await self.ctx.emit("error", message=fields["error"].message, data=fields["error"].model_dump())
        try:
            await self.store.transition(
                self.ctx.job_id, target, expect=RUNNING, where=owned_by(self.saq_job.attempts), message=message,
                timings=timings, accounting=self.ctx.accounting, **fields,
            )
        except (IllegalTransition, JobNotFound) as exc:
            log.warning("job outcome not recorded: %s", exc)
        observe_job(target.value, elapsed, timings)
        error = fields.get("error")
        reason = error.code if error else None
        log_transition(self.ctx.job_id, target, attempt=self.saq_job.attempts, elapsed_s=elapsed, reason=reason)
        return target.value

    async def fail(self, error: ErrorBody) -> str:
        return await self.finish(JobStatus.failed, message=error.message, error=error)

    async def requeue(self, message: str) -> None:
        try:
            await self.store.transition(
                self.ctx.job_id, JobStatus.queued, expect=RUNNING, where=owned_by(self.saq_job.attempts),
                message=message, stage=None, accounting=self.ctx.accounting,
            )
        except (IllegalTransition, JobNotFound) as exc:
            log.warning("job requeue not recorded: %s", exc)
        log_transition(
            self.ctx.job_id, JobStatus.queued, attempt=self.saq_job.attempts,
            elapsed_s=time.perf_counter() - self.started, reason=message,
        )


__all__ = ["Pipeline", "RetryJob", "WorkerState", "load_pipeline", "run_job"]
