"""The one structured log line per job transition (job id, function, attempt, elapsed time, reason)."""

from __future__ import annotations

import logging

from tab_common.logging import job_id_var
from tab_schemas.agent import JobStatus

log = logging.getLogger("tab_agent.jobs")


def log_transition(
    job_id: str, to: JobStatus, *, attempt: int, elapsed_s: float | None = None, reason: str | None = None
) -> None:
    """Log with the job id in the record even where no job context is set (API, sweeper)."""
    token = job_id_var.set(job_id)
    try:
        log.info(
            "job %s -> %s", job_id, to.value,
            extra={
                "function": "run_job", "to": to.value, "attempt": attempt,
                "elapsed_s": None if elapsed_s is None else round(elapsed_s, 3), "reason": reason,
            },
        )
    finally:
        job_id_var.reset(token)


__all__ = ["log_transition"]
