"""Operational surface of the agent: job metrics for autoscaling, the worker's health endpoint, API readiness."""

from __future__ import annotations

import asyncio
import socket

import httpx
from prometheus_client import REGISTRY

from tab_agent.config import Settings
from tab_agent.jobs.queue import make_queue
from tab_agent.jobs.store import make_store
from tab_agent.worker.health import create_health_app, embedded_server
from tests.agent.helpers import ok_pipeline, running_worker, wait_terminal


def sample(name: str, **labels: str) -> float:
    return REGISTRY.get_sample_value(name, labels) or 0.0


async def test_api_stays_ready_with_every_tool_service_down(client: httpx.AsyncClient) -> None:
    """Status reads need only Redis: a vision outage reports in /readyz but keeps the API in its Service."""
    response = await client.get("/readyz")
    assert response.status_code == 200, response.text
    checks = {c["name"]: c["ok"] for c in response.json()["checks"]}
    assert checks == {"redis": True, "vision": False, "geometry": False, "vlm": False}


async def test_queue_depth_and_job_outcomes_are_exported(
    client: httpx.AsyncClient, settings: Settings, scene_id: str
) -> None:
    ids = []
    for query in ("the chair", "the table"):
        response = await client.post("/v1/ground", json={"scene_id": scene_id, "query": query})
        assert response.status_code == 202, response.text
        ids.append(response.json()["job_id"])
    text = (await client.get("/metrics")).text
    assert "tab_agent_queue_depth 2.0" in text
    assert sample("tab_agent_jobs", state="queued") == 2

    succeeded = sample("tab_agent_jobs_finished_total", status="succeeded")
    durations = sample("tab_agent_job_duration_seconds_count", status="succeeded")
    waits = sample("tab_agent_queue_wait_seconds_count")
    stages = {s: sample("tab_agent_stage_duration_seconds_count", stage=s) for s in ("think", "build")}
    async with running_worker(settings, ok_pipeline):
        for job_id in ids:
            assert (await wait_terminal(client, job_id)).status.value == "succeeded"
    assert sample("tab_agent_jobs_finished_total", status="succeeded") == succeeded + 2
    assert sample("tab_agent_job_duration_seconds_count", status="succeeded") == durations + 2
    assert sample("tab_agent_queue_wait_seconds_count") == waits + 2
    assert {s: sample("tab_agent_stage_duration_seconds_count", stage=s) - n for s, n in stages.items()} == {
        "think": 2, "build": 2}
    await client.get("/metrics")
    assert sample("tab_agent_queue_depth") == 0


async def test_worker_health_endpoint_is_ready_once_the_worker_consumes(settings: Settings) -> None:
    store = make_store(settings)
    queue = make_queue(settings, store)
    started = asyncio.Event()
    app = create_health_app(store, queue, started)
    await queue.connect()
    try:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://worker") as http:
            assert (await http.get("/healthz")).status_code == 200
            before = await http.get("/readyz")
            assert before.status_code == 503
            assert {c["name"]: c["ok"] for c in before.json()["checks"]} == {"redis": True, "worker": False}
            started.set()
            assert (await http.get("/readyz")).status_code == 200
            metrics = (await http.get("/metrics")).text
            assert "tab_agent_queue_depth" in metrics and "tab_agent_job_duration_seconds_bucket" in metrics
    finally:
        await queue.disconnect()
        await store.close()


async def test_a_taken_health_port_costs_the_endpoint_not_the_worker(settings: Settings) -> None:
    """uvicorn exits the process when it cannot bind; inside the worker that must stay a logged error."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        store = make_store(settings)
        queue = make_queue(settings, store)
        server = embedded_server(create_health_app(store, queue, asyncio.Event()), "127.0.0.1", port)
        await asyncio.wait_for(server.serve_quietly(), timeout=10)
        await store.close()


async def test_http_metrics_keep_their_names_and_labels(client: httpx.AsyncClient) -> None:
    """Dashboards key on `tab_http_requests_total` / `tab_http_request_seconds` by service, method, route template
    (`unmatched` without one) and exact status; the instrumentator must keep all of them."""
    health = {"service": "agent", "method": "GET", "route": "/healthz"}
    job = {"service": "agent", "method": "GET", "route": "/v1/jobs/{job_id}"}
    stray = {"service": "agent", "method": "GET", "route": "unmatched"}
    before = (sample("tab_http_requests_total", **health, status="200"),
              sample("tab_http_requests_total", **job, status="404"),
              sample("tab_http_requests_total", **stray, status="404"),
              sample("tab_http_request_seconds_count", **health))
    await client.get("/healthz")
    assert (await client.get("/v1/jobs/nope")).status_code == 404
    await client.get("/no/such/route")
    after = (sample("tab_http_requests_total", **health, status="200"),
             sample("tab_http_requests_total", **job, status="404"),
             sample("tab_http_requests_total", **stray, status="404"),
             sample("tab_http_request_seconds_count", **health))
    assert [a - b for a, b in zip(after, before, strict=True)] == [1, 1, 1, 1]
