"""The URLs a job's JSON carries: where to poll, follow, cancel, view and download it (relative to the API root).

Kept apart from the routes so every answer about a job (POST /v1/ground, GET, list, cancel) links the same way.
"""

from __future__ import annotations

from tab_common.artifacts import job_ref
from tab_schemas.agent import ACTIVE_STATUSES, GroundAccepted, JobLinks, JobPublic, JobStatus
from tab_schemas.endpoints import API_PREFIX

#: Seconds a client should wait before polling an active job again (`Retry-After`).
POLL_AFTER_S = 1
#: Downloads built from a finished job's box (see `tab_agent.exports`).
EXPORTS = ("target.ply", "box.ply", "scanrefer.json")


def job_url(job_id: str) -> str:
    return f"{API_PREFIX}/jobs/{job_id}"


def job_links(job: JobPublic) -> JobLinks:
    """Links of `job`; exports and artifact URLs only once it has a result."""
    base = job_url(job.job_id)
    exports: dict[str, str] = {}
    artifacts: dict[str, str] = {}
    if job.result is not None:
        exports = {name: f"{base}/exports/{name}" for name in EXPORTS}
        prefix = job_ref(job.job_id)
        artifacts = {key: f"{base}/artifacts/{ref[len(prefix):]}" for key, ref in job.result.artifacts.items()
                     if ref.startswith(prefix)}
    return JobLinks(job=base, events=f"{base}/events", cancel=f"{base}/cancel", artifacts=f"{base}/artifacts",
                    viewer=f"/viewer/jobs/{job.job_id}", exports=exports, result_artifacts=artifacts)


def with_links(job: JobPublic) -> JobPublic:
    return job.model_copy(update={"links": job_links(job)})


def accepted(job: JobPublic) -> GroundAccepted:
    links = job_links(job)
    return GroundAccepted(job_id=job.job_id, status=job.status, status_url=links.job, events_url=links.events,
                          links=links)


def poll_headers(status: JobStatus) -> dict[str, str]:
    """`Retry-After` for a job still queued or running; nothing once it has finished."""
    return {"Retry-After": str(POLL_AFTER_S)} if status in ACTIVE_STATUSES else {}


__all__ = ["EXPORTS", "POLL_AFTER_S", "accepted", "job_links", "job_url", "poll_headers", "with_links"]
