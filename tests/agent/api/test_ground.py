"""POST /v1/ground: acceptance, idempotency and bad input, always in the error envelope."""

from __future__ import annotations

import httpx
import pytest

from tab_schemas.agent import GroundAccepted, JobPublic


def _error(response: httpx.Response) -> str:
    body = response.json()
    assert set(body) == {"error"} and {"code", "message"} <= set(body["error"])
    return str(body["error"]["code"])


async def test_ground_accepts_job_and_points_to_status(client: httpx.AsyncClient, scene_id: str) -> None:
    response = await client.post("/v1/ground", json={"scene_id": scene_id, "query": "the red chair"})
    assert response.status_code == 202
    accepted = GroundAccepted.model_validate(response.json())
    assert accepted.status.value == "queued"
    assert accepted.status_url == f"/v1/jobs/{accepted.job_id}"
    job = JobPublic.model_validate((await client.get(accepted.status_url)).json())
    assert (job.scene_id, job.query, job.status.value, job.attempts) == (scene_id, "the red chair", "queued", 0)


async def test_ground_unknown_scene_is_404_scene_not_found(client: httpx.AsyncClient) -> None:
    response = await client.post("/v1/ground", json={"scene_id": "nope", "query": "the chair"})
    assert response.status_code == 404
    assert _error(response) == "scene_not_found"


async def test_ground_empty_and_overlong_query_are_422(client: httpx.AsyncClient, scene_id: str) -> None:
    for query in ("", "x" * 1001):
        response = await client.post("/v1/ground", json={"scene_id": scene_id, "query": query})
        assert response.status_code == 422
        assert _error(response) == "validation_error"
        assert response.json()["error"]["details"]["param"] == "query"
    ok = await client.post("/v1/ground", json={"scene_id": scene_id, "query": "x" * 1000})
    assert ok.status_code == 202


async def test_ground_malformed_json_is_422_invalid_json(client: httpx.AsyncClient) -> None:
    response = await client.post(
        "/v1/ground", content=b'{"scene_id": "a", "query": ', headers={"Content-Type": "application/json"}
    )
    assert response.status_code == 422
    assert _error(response) == "invalid_json"


async def test_ground_unknown_option_is_422(client: httpx.AsyncClient, scene_id: str) -> None:
    response = await client.post("/v1/ground", json={"scene_id": scene_id, "query": "q", "options": {"stee": 1}})
    assert response.status_code == 422
    assert _error(response) == "validation_error"


@pytest.mark.parametrize("value", [None, 1.5, "maybe", [True], {"on": True}, "NaN", 10**400])
async def test_ground_bad_cross_view_check_is_422(client: httpx.AsyncClient, scene_id: str, value: object) -> None:
    body = {"scene_id": scene_id, "query": "q", "options": {"cross_view_check": value}}
    response = await client.post("/v1/ground", json=body)
    assert response.status_code == 422
    assert _error(response) == "validation_error"


async def test_idempotency_key_returns_the_same_job(client: httpx.AsyncClient, scene_id: str) -> None:
    body = {"scene_id": scene_id, "query": "the lamp"}
    headers = {"Idempotency-Key": "retry-1"}
    first = await client.post("/v1/ground", json=body, headers=headers)
    again = await client.post("/v1/ground", json={**body, "options": {}}, headers=headers)
    assert first.status_code == again.status_code == 202
    assert first.json()["job_id"] == again.json()["job_id"]
    listed = (await client.get("/v1/jobs")).json()
    assert listed["count"] == 1
    other = await client.post("/v1/ground", json=body, headers={"Idempotency-Key": "retry-2"})
    assert other.json()["job_id"] != first.json()["job_id"]


async def test_idempotency_key_with_another_body_is_409(client: httpx.AsyncClient, scene_id: str) -> None:
    headers = {"Idempotency-Key": "k"}
    await client.post("/v1/ground", json={"scene_id": scene_id, "query": "the lamp"}, headers=headers)
    response = await client.post("/v1/ground", json={"scene_id": scene_id, "query": "the desk"}, headers=headers)
    assert response.status_code == 409
    assert _error(response) == "idempotency_conflict"


async def test_unknown_job_is_404_job_not_found(client: httpx.AsyncClient) -> None:
    for method, path in (("GET", "/v1/jobs/abc"), ("DELETE", "/v1/jobs/abc"), ("POST", "/v1/jobs/abc/cancel"),
                         ("GET", "/v1/jobs/abc/events"), ("GET", "/v1/jobs/abc/exports/box.ply"),
                         ("GET", "/v1/jobs/abc/artifacts")):
        response = await client.request(method, path)
        assert response.status_code == 404, path
        assert _error(response) == "job_not_found"
