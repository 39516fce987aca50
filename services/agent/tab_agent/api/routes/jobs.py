"""/v1/jobs: state, events, cancellation, deletion, listing, artifacts and exports of grounding jobs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Path, Query, Request, Response
from fastapi.responses import FileResponse
from fastapi.sse import EventSourceResponse
from starlette.background import BackgroundTask

from tab_agent.api import downloads
from tab_agent.api.deps import DataRootDep, JobStoreDep, QueueDep, SettingsDep, StreamStoreDep
from tab_agent.api.links import poll_headers, with_links
from tab_agent.api.sse import StreamSlots, job_event_stream
from tab_agent.job_artifacts import artifact_path, list_artifacts
from tab_agent.jobs import service
from tab_agent.jobs.store import JobNotFound, JobStore
from tab_common.auth import TenantDep
from tab_common.errors import ERROR_RESPONSES, InvalidInput, NotFound
from tab_schemas.agent import JobArtifactList, JobList, JobPublic, JobStatus
from tab_schemas.endpoints import API_PREFIX

router = APIRouter(prefix=f"{API_PREFIX}/jobs", tags=["jobs"], responses=ERROR_RESPONSES)

JobId = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")]
LastEventId = Annotated[str | None, Header(alias="Last-Event-ID", pattern=r"^\d+-\d+$")]
_RETRY_AFTER = {"Retry-After": {"description": "Seconds to wait before polling again (queued or running jobs).",
                                "schema": {"type": "integer"}}}
_BINARY = {"content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
                       "application/json": {"schema": {"type": "array", "items": {"type": "object"}}}},
           "description": "The file"}


async def _job(store: JobStore, job_id: str, tenant: str) -> JobPublic:
    """The tenant's job; another tenant's is a 404 like a missing one."""
    try:
        return await store.get(job_id, tenant)
    except JobNotFound as exc:
        raise NotFound(str(exc), code="job_not_found", details={"job_id": job_id}) from exc


@router.get("", response_model=JobList)
async def list_jobs(
    store: JobStoreDep,
    tenant: TenantDep,
    status: JobStatus | None = None,
    cursor: Annotated[str | None, Query(max_length=32)] = None,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
) -> JobList:
    """Jobs, newest first; pass `next_cursor` back as `cursor` for the next page."""
    if cursor is not None and not cursor.isdigit():
        raise InvalidInput("cursor is not one this API issued", code="invalid_cursor")
    after = float(cursor) if cursor is not None else None
    jobs, next_cursor = await store.list(status=status, cursor=after, limit=limit, tenant=tenant.id)
    return JobList(data=[with_links(j) for j in jobs], count=len(jobs),
                   next_cursor=None if next_cursor is None else f"{next_cursor:.0f}")


@router.get("/{job_id}", response_model=JobPublic, responses={200: {"headers": _RETRY_AFTER}})
async def get_job(job_id: JobId, store: JobStoreDep, tenant: TenantDep, response: Response) -> JobPublic:
    """Status, stage, progress, result or error, timings, accounting and links of a job."""
    job = await _job(store, job_id, tenant.id)
    response.headers.update(poll_headers(job.status))
    return with_links(job)


@router.post("/{job_id}/cancel", status_code=202, response_model=JobPublic)
async def cancel_job(job_id: JobId, store: JobStoreDep, queue: QueueDep, tenant: TenantDep) -> JobPublic:
    """Cancel a job: a queued one at once, a running one at its next check; a finished one is a 409."""
    await _job(store, job_id, tenant.id)
    return with_links(await service.cancel(store=store, queue=queue, job_id=job_id))


@router.delete("/{job_id}", status_code=204, response_class=Response)
async def delete_job(job_id: JobId, store: JobStoreDep, data_root: DataRootDep, tenant: TenantDep) -> Response:
    """Remove a finished job, its events and its files; an active job is a 409 `job_active` (cancel it first)."""
    await _job(store, job_id, tenant.id)
    await service.remove(store=store, data_root=data_root, job_id=job_id)
    return Response(status_code=204)


@router.get(
    "/{job_id}/events",
    response_model=None,
    responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}}, "description": "SSE"}},
)
async def job_events(
    job_id: JobId, streams: StreamStoreDep, settings: SettingsDep, tenant: TenantDep, request: Request,
    last_event_id: LastEventId = None,
) -> EventSourceResponse:
    """Server-sent events of a job, replayed from the start (or after Last-Event-ID), ending at its terminal event."""
    await _job(streams, job_id, tenant.id)
    slots: StreamSlots = request.app.state.stream_slots
    slot = slots.acquire()
    stream = slot.wrap(job_event_stream(streams, job_id, last_event_id, settings.sse_keepalive_s))
    return EventSourceResponse(stream, headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
                               background=BackgroundTask(slot.release))


@router.get("/{job_id}/artifacts", response_model=JobArtifactList)
async def list_job_artifacts(
    job_id: JobId, store: JobStoreDep, data_root: DataRootDep, tenant: TenantDep
) -> JobArtifactList:
    """Files the job wrote under jobs/<id>/ (masks, marked views, trace, result)."""
    await _job(store, job_id, tenant.id)
    files = list_artifacts(data_root, job_id)
    return JobArtifactList(data=files, count=len(files))


@router.get("/{job_id}/artifacts/{name:path}", response_class=FileResponse)
async def get_job_artifact(
    job_id: JobId, name: str, store: JobStoreDep, data_root: DataRootDep, tenant: TenantDep
) -> FileResponse:
    """Download one artifact of the job."""
    await _job(store, job_id, tenant.id)
    return FileResponse(artifact_path(data_root, job_id, name))


@router.get("/{job_id}/exports/{name}", response_class=Response, responses={200: _BINARY})
async def get_job_export(
    job_id: JobId, name: downloads.ExportName, store: JobStoreDep, data_root: DataRootDep, tenant: TenantDep
) -> Response:
    """A finished job's box for other tools: coloured target cloud (PLY), box mesh (PLY), ScanRefer prediction."""
    await _job(store, job_id, tenant.id)
    return await downloads.export(store, data_root, job_id, name)
