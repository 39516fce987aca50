"""POST /v1/ground: submit a grounding job."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Response

from tab_agent.api.deps import DataRootDep, JobStoreDep, QueueDep, SettingsDep
from tab_agent.api.links import accepted, poll_headers
from tab_agent.jobs import service
from tab_agent.scenes import get_scene
from tab_common.auth import TenantDep
from tab_common.errors import ERROR_RESPONSES
from tab_schemas.agent import GroundAccepted, GroundRequest
from tab_schemas.endpoints import API_PREFIX

router = APIRouter(prefix=API_PREFIX, tags=["ground"], responses=ERROR_RESPONSES)

IdempotencyKey = Annotated[
    str | None,
    Header(alias="Idempotency-Key", min_length=1, max_length=200, description="Retried POSTs return the same job."),
]


_ACCEPTED = {
    202: {
        "description": "Accepted: the job is queued. `Location` is the job's URL; poll it (honouring `Retry-After`) "
        "or follow `events_url`. A retried POST with the same Idempotency-Key answers the same job.",
        "headers": {
            "Location": {"description": "URL of the job (GET /v1/jobs/{id}).", "schema": {"type": "string"}},
            "Retry-After": {"description": "Seconds before the first poll.", "schema": {"type": "integer"}},
        },
    }
}


@router.post("/ground", status_code=202, response_model=GroundAccepted, responses=_ACCEPTED)
async def ground(
    body: GroundRequest, store: JobStoreDep, queue: QueueDep, settings: SettingsDep, data_root: DataRootDep,
    response: Response, tenant: TenantDep, idempotency_key: IdempotencyKey = None,
) -> GroundAccepted:
    """Ground a sentence in a registered scene; poll `Location` / `status_url` or follow `events_url`."""
    get_scene(data_root, body.scene_id, tenant.id)
    job = await service.submit(
        store=store, queue=queue, settings=settings, request=body, idempotency_key=idempotency_key, tenant=tenant
    )
    answer = accepted(job)
    response.headers.update({"Location": answer.status_url, **poll_headers(job.status)})
    return answer
