"""The job state machine: which moves are legal, refused explicitly (saq's Status sets, made strict)."""

from __future__ import annotations

from tab_schemas.agent import TERMINAL_STATUSES, JobStatus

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


class IllegalTransition(Exception):
    """A move the state machine refuses, e.g. succeeded -> running."""

    def __init__(self, job_id: str, current: JobStatus, target: JobStatus) -> None:
        super().__init__(f"job {job_id}: illegal transition {current.value} -> {target.value}")
        self.job_id = job_id
        self.current = current
        self.target = target


def check_transition(job_id: str, current: JobStatus, target: JobStatus) -> None:
    """Raise `IllegalTransition` unless `current -> target` is a legal move."""
    if target not in _ALLOWED[current]:
        raise IllegalTransition(job_id, current, target)


def is_terminal(status: JobStatus) -> bool:
    return status in TERMINAL_STATUSES


__all__ = ["IllegalTransition", "check_transition", "is_terminal"]
