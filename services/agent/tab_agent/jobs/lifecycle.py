"""A job's life in one place: the legal status moves, and the named moves the API, the worker and the sweeper make.

The status graph (saq's Status sets, made strict) says which moves exist at all; each named move narrows it to
the one situation it is made in, checked inside the store's WATCH/MULTI transaction:

- `create`: a new job, queued (the API).
- `cancel_queued`: queued -> cancelled (the API; a running job is flagged instead and ends through `finish`).
- `claim`: queued -> running for saq attempt N, or running -> running when an earlier attempt's loss was never
  recorded (its sweeper died between the saq record and the public one).
- `finish`: running -> succeeded / failed / cancelled, by the attempt that owns the job.
- `requeue`: running -> queued, by the attempt that owns the job (tool outage, worker shutdown).
- `sweep`: running -> queued, or failed `worker_lost` on the last attempt, for the attempt the sweeper found
  orphaned (`tab_agent.jobs.saq_compat` decides that on saq's records and calls this).

"This attempt owns the job" is `owns`, and only `owns`: the public state is `running` with `attempts` equal to
the attempt's saq attempt number. An attempt whose worker was presumed dead and swept therefore can never end,
or requeue, the attempt that replaced it; the worker's heartbeat asks `owns` too and stops a superseded attempt.
Every move made logs one structured line (`log_transition`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from tab_common.auth import OPEN_TENANT
from tab_common.logging import bound_ids
from tab_schemas.agent import TERMINAL_STATUSES, JobPublic, JobStatus
from tab_schemas.common import ErrorBody

if TYPE_CHECKING:
    from tab_agent.jobs.store import JobStore

log = logging.getLogger("tab_agent.jobs")

#: Error code (and saq's swept-error message) of a job whose worker died on its last attempt.
SWEPT = "worker_lost"

_ALLOWED: dict[JobStatus, frozenset[JobStatus]] = {
    JobStatus.queued: frozenset({JobStatus.running, JobStatus.cancelled, JobStatus.failed}),
    # running -> queued: the job is retried (worker lost, tool outage, worker shutdown);
    # running -> running: a later attempt takes over from one whose loss was not recorded (its sweeper died)
    JobStatus.running: frozenset(
        {JobStatus.queued, JobStatus.running, JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled}
    ),
    JobStatus.succeeded: frozenset(),
    JobStatus.failed: frozenset(),
    JobStatus.cancelled: frozenset(),
}


class JobNotFound(LookupError):
    """No job with this id (never created, or expired)."""

    def __init__(self, job_id: str) -> None:
        super().__init__(f"job not found: {job_id}")
        self.job_id = job_id


class IllegalTransition(Exception):
    """A move the lifecycle refuses, e.g. succeeded -> running, or a finish by an attempt that lost the job."""

    def __init__(self, job_id: str, current: JobStatus, target: JobStatus) -> None:
        super().__init__(f"job {job_id}: illegal transition {current.value} -> {target.value}")
        self.job_id = job_id
        self.current = current
        self.target = target


def is_terminal(status: JobStatus) -> bool:
    return status in TERMINAL_STATUSES


def owns(job: JobPublic, attempt: int) -> bool:
    """Whether saq attempt `attempt` owns the job's public state (the one definition of ownership)."""
    return job.status == JobStatus.running and job.attempts == attempt


@dataclass(frozen=True)
class Move:
    """One named move: where it goes and the condition on the current state under which it may be made."""

    name: str
    target: JobStatus
    admits: Callable[[JobPublic], bool]

    def check(self, job_id: str, current: JobPublic) -> None:
        """Raise `IllegalTransition` unless this move may be made from `current` (the store calls this under
        WATCH, so the check and the write see the same state)."""
        if self.target not in _ALLOWED[current.status] or not self.admits(current):
            raise IllegalTransition(job_id, current.status, self.target)


def _claim(attempt: int) -> Move:
    def claimable(job: JobPublic) -> bool:
        return job.status == JobStatus.queued or (job.status == JobStatus.running and job.attempts < attempt)

    return Move("claim", JobStatus.running, claimable)


def _owned(name: str, target: JobStatus, attempt: int) -> Move:
    return Move(name, target, lambda job: owns(job, attempt))


CANCEL_QUEUED = Move("cancel", JobStatus.cancelled, lambda job: job.status == JobStatus.queued)


def log_transition(
    job_id: str, to: JobStatus, *, attempt: int, elapsed_s: float | None = None, reason: str | None = None
) -> None:
    """The one structured log line per move; it carries the job id even where no job context is set (API,
    sweeper)."""
    with bound_ids(job_id=job_id):
        log.info(
            "job %s -> %s", job_id, to.value,
            extra={
                "function": "run_job", "to": to.value, "attempt": attempt,
                "elapsed_s": None if elapsed_s is None else round(elapsed_s, 3), "reason": reason,
            },
        )


async def create(store: JobStore, job: JobPublic, tenant: str = OPEN_TENANT) -> None:
    """Store a new queued job (the caller enqueues it with saq next)."""
    await store.create(job, tenant)
    log_transition(job.job_id, JobStatus.queued, attempt=0)


async def cancel_queued(store: JobStore, job_id: str) -> JobPublic:
    """Cancel a job that no worker has claimed; `IllegalTransition` when one has (or it is finished)."""
    job = await store.transition(job_id, CANCEL_QUEUED, message="cancelled while queued")
    log_transition(job_id, JobStatus.cancelled, attempt=job.attempts, reason="cancelled while queued")
    return job


async def claim(store: JobStore, job_id: str, attempt: int) -> JobPublic | None:
    """Make saq attempt `attempt` the job's running attempt; None when the job is not there to run (cancelled
    while queued, finished, expired, or already claimed by this or a later attempt)."""
    try:
        job = await store.transition(
            job_id, _claim(attempt), attempts=attempt, started_at=datetime.now(UTC), stage=None, progress=0.0,
            error=None,
        )
    except (IllegalTransition, JobNotFound) as exc:
        log.info("job not run: %s", exc)
        return None
    log_transition(job_id, JobStatus.running, attempt=attempt)
    return job


async def finish(
    store: JobStore, job_id: str, attempt: int, target: JobStatus, *, elapsed_s: float, message: str | None = None,
    **fields: Any,
) -> bool:
    """End the job as `target` if `attempt` still owns it; False (logged) when it does not."""
    if not is_terminal(target):
        raise ValueError(f"finish goes to a terminal status, not {target.value}")
    recorded = await _owned_move(store, job_id, _owned("finish", target, attempt), message, fields)
    error: ErrorBody | None = fields.get("error")
    log_transition(job_id, target, attempt=attempt, elapsed_s=elapsed_s, reason=error.code if error else None)
    return recorded


async def requeue(
    store: JobStore, job_id: str, attempt: int, *, message: str, elapsed_s: float, **fields: Any
) -> bool:
    """Hand the job back to the queue if `attempt` still owns it (saq retries it); False when it does not."""
    recorded = await _owned_move(store, job_id, _owned("requeue", JobStatus.queued, attempt), message,
                                 {"stage": None, **fields})
    log_transition(job_id, JobStatus.queued, attempt=attempt, elapsed_s=elapsed_s, reason=message)
    return recorded


async def sweep(store: JobStore, job_id: str, attempt: int, retrying: bool) -> bool:
    """The public side of sweeping attempt `attempt` of a job whose worker is gone: back to queued when saq
    retries it, else failed `worker_lost`. A later attempt's state is left alone."""
    if retrying:
        move = _owned("sweep", JobStatus.queued, attempt)
        message, fields = f"worker lost; retrying (attempt {attempt + 1})", {}
    else:
        failure = ErrorBody(code=SWEPT, message=f"worker lost on the last of {attempt} attempts")
        move = _owned("sweep", JobStatus.failed, attempt)
        message, fields = failure.message, {"error": failure}
    try:
        await store.transition(job_id, move, message=message, stage=None, **fields)
    except (IllegalTransition, JobNotFound) as exc:
        log.info("sweep left public state of job %s as is: %s", job_id, exc)
        return False
    log_transition(job_id, move.target, attempt=attempt, reason=SWEPT)
    return True


async def still_owns(store: JobStore, job_id: str, attempt: int) -> bool:
    """The heartbeat's question: is `attempt` still the job's running attempt?"""
    return owns(await store.get(job_id), attempt)


async def _owned_move(store: JobStore, job_id: str, move: Move, message: str | None, fields: dict[str, Any]) -> bool:
    try:
        await store.transition(job_id, move, message=message, **fields)
    except (IllegalTransition, JobNotFound) as exc:
        log.warning("job %s not recorded: %s", move.name, exc)
        return False
    return True


__all__ = [
    "CANCEL_QUEUED", "SWEPT", "IllegalTransition", "JobNotFound", "Move", "cancel_queued", "claim", "create", "finish",
    "is_terminal", "log_transition", "owns", "requeue", "still_owns", "sweep",
]
