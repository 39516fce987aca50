"""Submitting, cancelling and removing jobs: the logic behind POST /v1/ground, POST /v1/jobs/{id}/cancel and
DELETE /v1/jobs/{id}."""

from __future__ import annotations

import asyncio
import hashlib
import logging
import shutil
import uuid
from datetime import UTC, datetime
from pathlib import Path

from tab_agent.config import Settings
from tab_agent.job_artifacts import job_dir
from tab_agent.jobs import lifecycle
from tab_agent.jobs import queue as jobqueue
from tab_agent.jobs.lifecycle import IllegalTransition, JobNotFound
from tab_agent.jobs.queue import GroundingQueue
from tab_agent.jobs.store import JobStore
from tab_common.auth import OPEN_TENANT, Tenant
from tab_common.errors import ServiceError
from tab_common.logging import current_request_id
from tab_schemas.agent import GroundRequest, JobPublic, JobStatus

log = logging.getLogger(__name__)


class IdempotencyConflict(ServiceError):
    status_code = 409
    code = "idempotency_conflict"


class JobFinished(ServiceError):
    status_code = 409
    code = "job_finished"


class JobActive(ServiceError):
    status_code = 409
    code = "job_active"


class QuotaExceeded(ServiceError):
    """The tenant has as many jobs queued or running as its quota allows; retry when one finishes."""

    status_code = 429
    code = "quota_exceeded"


def fingerprint(request: GroundRequest) -> str:
    """Hash of the normalised request: a retried POST with the same meaning matches, defaults included."""
    return hashlib.sha256(request.model_dump_json().encode()).hexdigest()


async def submit(
    *, store: JobStore, queue: GroundingQueue, settings: Settings, request: GroundRequest,
    idempotency_key: str | None, tenant: Tenant | None = None,
) -> JobPublic:
    """Create and enqueue a job, or return the one an earlier POST with the same Idempotency-Key created.

    Idempotency keys are the tenant's own; a new job beyond the tenant's in-flight quota is a 429.
    """
    tenant_id = tenant.id if tenant else OPEN_TENANT
    if tenant is not None and await store.in_flight(tenant_id) >= tenant.max_jobs_in_flight:
        raise QuotaExceeded(
            f"tenant has {tenant.max_jobs_in_flight} jobs queued or running, its quota",
            details={"max_jobs_in_flight": tenant.max_jobs_in_flight}, headers={"Retry-After": "5"},
        )
    job_id = uuid.uuid4().hex
    if idempotency_key:
        existing = await store.claim_idempotency(idempotency_key, job_id, fingerprint(request), tenant_id)
        if existing is not None:
            other_id, other_print = existing
            if other_print != fingerprint(request):
                raise IdempotencyConflict(
                    "this Idempotency-Key was used with a different request body",
                    details={"job_id": other_id},
                )
            try:
                return await store.get(other_id, tenant_id)
            except JobNotFound:
                log.info("idempotent replay of job %s, not stored yet", other_id)
                return _new_job(other_id, request)
    job = _new_job(job_id, request)
    await lifecycle.create(store, job, tenant_id)
    await jobqueue.enqueue(queue, settings, job_id, current_request_id())
    return job


def _new_job(job_id: str, request: GroundRequest) -> JobPublic:
    return JobPublic(
        job_id=job_id, scene_id=request.scene_id, query=request.query, options=request.options,
        status=JobStatus.queued, created_at=datetime.now(UTC), object_id=request.object_id, ann_id=request.ann_id,
    )


async def cancel(*, store: JobStore, queue: GroundingQueue, job_id: str) -> JobPublic:
    """Queued: cancelled at once. Running: flag the worker (it stops at its next check). Finished: 409."""
    job = await store.get(job_id)
    if job.status == JobStatus.queued:
        try:
            job = await lifecycle.cancel_queued(store, job_id)
            await jobqueue.abort(queue, job_id, "cancelled")
            return job
        except IllegalTransition:
            job = await store.get(job_id)
    if job.status == JobStatus.running:
        await store.request_cancel(job_id)
        await store.emit(job_id, "status", message="cancellation requested", data={"status": "running"})
        return job
    raise JobFinished(f"job {job_id} already {job.status.value}", details={"status": job.status.value})


async def remove(*, store: JobStore, data_root: Path, job_id: str) -> None:
    """Delete a finished job's state, events and files; an active one is a 409 (cancel it first)."""
    try:
        await store.delete_finished(job_id)
    except IllegalTransition as exc:
        raise JobActive(
            f"job {job_id} is {exc.current.value}; cancel it (POST /v1/jobs/{job_id}/cancel) before deleting it",
            details={"status": exc.current.value},
        ) from exc
    await asyncio.to_thread(shutil.rmtree, job_dir(data_root, job_id), ignore_errors=True)
    log.info("job %s deleted", job_id)


__all__ = ["IdempotencyConflict", "JobActive", "JobFinished", "QuotaExceeded", "cancel", "fingerprint", "remove",
           "submit"]
