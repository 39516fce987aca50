"""The saq queue of grounding jobs, taught to mirror sweeps into the public job state.

saq's sweeper finds active jobs whose heartbeat stopped (a killed worker) and either requeues them or aborts
them after the last attempt. The public state must follow: running -> queued (retried), or running -> failed
with reason `worker_lost`. The public state is written before saq requeues, so a new worker never sees a
job that still says "running".
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

from redis.asyncio import Redis
from saq import Job, Status
from saq.queue.redis import RedisQueue

from tab_agent.config import Settings
from tab_agent.jobs.states import IllegalTransition
from tab_agent.jobs.store import JobNotFound, JobStore
from tab_agent.jobs.translog import log_transition
from tab_schemas.agent import JobStatus
from tab_schemas.common import ErrorBody

log = logging.getLogger(__name__)

SWEPT = "worker_lost"
JOB_FUNCTION = "run_job"


class GroundingQueue(RedisQueue):
    """saq's Redis queue plus the public-state bookkeeping of swept jobs."""

    def __init__(self, redis: Redis, *, name: str, store: JobStore, abort_wait_s: float, settle_s: float) -> None:
        super().__init__(redis, name=name, swept_error_message=SWEPT)
        self.store = store
        self.abort_wait_s = abort_wait_s
        self.settle_s = settle_s
        self._connected_at = 0.0

    async def connect(self) -> None:
        """Keep one standing subscription on saq's pub/sub multiplexer.

        Without it the multiplexer closes and reopens its Redis pub/sub connection around every wait of the
        sweeper; a reopen cancelled mid-subscribe wedged the sweeper for good (seen with short abort waits).
        """
        await super().connect()
        self._connected_at = time.monotonic()
        self._standing = await self._pubsub.subscribe(self.job_id("__standing__"))

    async def sweep(self, lock: int = 60, abort: float = 5.0) -> list[str]:
        """saq's sweep, after letting just-dequeued jobs turn active.

        A worker moves a job into the active list and marks it active a moment later; saq sweeps any
        non-active job it finds there, so a sweep in that window would abort a healthy job. The window is
        widest at worker start (first dequeue and first sweep coincide), so no sweep runs in the first
        `settle_s` seconds.
        """
        if time.monotonic() - self._connected_at < self.settle_s:
            return []
        for _ in range(10):
            if not await self._fresh_dequeues():
                break
            await asyncio.sleep(0.05)
        return await super().sweep(lock, abort=self.abort_wait_s)

    async def _fresh_dequeues(self) -> bool:
        ids = await self.redis.lrange(self._active, 0, -1)
        jobs = [self.deserialize(raw) for raw in await self.redis.mget(ids)] if ids else []
        return any(job is not None and job.status == Status.QUEUED for job in jobs)

    async def retry(self, job: Job, error: str | None) -> None:
        if error == SWEPT:
            await self._mirror(job, JobStatus.queued, f"worker lost; retrying (attempt {job.attempts + 1})")
        await super().retry(job, error)

    async def finish(self, job: Job, status: Status, *, result: Any = None, error: str | None = None,
                     **kwargs: Any) -> None:
        if status == Status.ABORTED and error == SWEPT:
            failure = ErrorBody(code=SWEPT, message=f"worker lost on the last of {job.attempts} attempts")
            await self._mirror(job, JobStatus.failed, failure.message, error=failure)
        await super().finish(job, status, result=result, error=error, **kwargs)

    async def _mirror(self, job: Job, target: JobStatus, message: str, **fields: Any) -> None:
        # failing is allowed from queued too: a live-but-starved worker may have requeued the job on its abort
        expect = frozenset({JobStatus.running, JobStatus.queued} if target == JobStatus.failed else {JobStatus.running})
        job_id = job.key
        try:
            await self.store.transition(job_id, target, expect=expect, message=message, stage=None, **fields)
        except (IllegalTransition, JobNotFound) as exc:
            log.info("sweep left job %s as is: %s", job_id, exc)
            return
        log_transition(job_id, target, attempt=job.attempts, reason=SWEPT)


def make_queue(settings: Settings, store: JobStore) -> GroundingQueue:
    """saq needs raw bytes from Redis, so it gets its own connection pool."""
    return GroundingQueue(
        Redis.from_url(settings.redis_url), name=settings.queue_name, store=store,
        abort_wait_s=settings.sweep_abort_wait_s, settle_s=float(settings.heartbeat_s),
    )


async def enqueue(queue: GroundingQueue, settings: Settings, job_id: str) -> None:
    """Enqueue with the retry, heartbeat and timeout policy declared here, once."""
    await queue.enqueue(
        JOB_FUNCTION,
        key=job_id,
        job_id=job_id,
        timeout=settings.job_timeout_s + settings.heartbeat_s,
        heartbeat=settings.heartbeat_s,
        retries=settings.max_attempts,
        retry_delay=settings.retry_delay_s,
        retry_backoff=True,
        ttl=settings.job_ttl_s,
    )


async def abort(queue: GroundingQueue, job_id: str, reason: str) -> None:
    """Drop a queued job from saq (a worker that already dequeued it will find it cancelled)."""
    job = await queue.job(job_id)
    if job is not None and job.status not in (Status.COMPLETE, Status.FAILED, Status.ABORTED):
        await queue.abort(job, reason)


__all__ = ["JOB_FUNCTION", "SWEPT", "GroundingQueue", "abort", "enqueue", "make_queue"]
