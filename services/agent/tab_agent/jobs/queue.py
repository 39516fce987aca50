"""The saq queue of grounding jobs: how it is built, and the enqueue and abort policy, declared once.

saq itself is wrapped in `tab_agent.jobs.saq_compat` (its internals we override); the public job state that its
sweeper changes goes through `tab_agent.jobs.lifecycle.sweep`.
"""

from __future__ import annotations

from functools import partial

from redis.asyncio import Redis
from saq import Status

from tab_agent.config import Settings
from tab_agent.jobs import lifecycle
from tab_agent.jobs.saq_compat import GroundingQueue
from tab_agent.jobs.store import JobStore

#: The saq function name every grounding job runs (`tab_agent.worker.runner.run_job`).
JOB_FUNCTION = "run_job"


def make_queue(settings: Settings, store: JobStore) -> GroundingQueue:
    """saq needs raw bytes from Redis, so it gets its own connection pool."""
    return GroundingQueue(
        Redis.from_url(settings.redis_url), name=settings.queue_name, on_swept=partial(lifecycle.sweep, store),
        orphan_after_s=float(settings.heartbeat_s), swept_error=lifecycle.SWEPT,
    )


async def enqueue(queue: GroundingQueue, settings: Settings, job_id: str, request_id: str | None = None) -> None:
    """Enqueue with the retry, heartbeat and timeout policy declared here, once; `request_id` (the submitting
    request's) goes with the job, so its worker's log lines and tool calls carry it."""
    await queue.enqueue(
        JOB_FUNCTION,
        key=job_id,
        job_id=job_id,
        request_id=request_id,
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


__all__ = ["JOB_FUNCTION", "GroundingQueue", "abort", "enqueue", "make_queue"]
