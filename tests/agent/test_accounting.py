"""One accountant: a real grounding job through the worker, the real pipeline and the real services (in process).

The job's live view (GET /v1/jobs/{id} while it runs) and its result show the same per-kind counts, because the
pipeline's Meter is their only source; an HTTP retry shows as a retry, not as a second model call.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import httpx
from fastapi import FastAPI

from tab_agent.config import Settings
from tab_agent.main import create_app
from tab_agent.pipeline import run_grounding
from tab_schemas.agent import JobAccounting, JobPublic
from tests.agent.helpers import api_client, running_worker, wait_terminal
from tests.agent.pipeline.stack import make_scene, service_apps

FLAKY_PATH = "/v1/parse-query"


class Router(httpx.AsyncBaseTransport):
    """Routes by host to in-process apps; the first POST to `FLAKY_PATH` gets a 503 before reaching its app."""

    def __init__(self, apps: dict[str, FastAPI]) -> None:
        self.apps = {host: httpx.ASGITransport(app=app) for host, app in apps.items()}
        self.failed = 0
        self.reached: dict[str, int] = {}

    async def handle_async_request(self, request: httpx.Request) -> httpx.Response:
        if request.url.path == FLAKY_PATH and not self.failed:
            self.failed += 1
            return httpx.Response(503, json={"error": {"code": "unavailable", "message": "warming up"}})
        self.reached[request.url.path] = self.reached.get(request.url.path, 0) + 1
        return await self.apps[request.url.host].handle_async_request(request)


async def test_live_view_and_result_agree_and_an_http_retry_is_not_a_model_call(
    settings: Settings, data_root: Path
) -> None:
    q = next(q for q in make_scene(data_root, "synthAcc", seed=3, frames=30) if q.unique)
    tuned = settings.model_copy(update={
        "vision_urls": ["http://vision"], "geometry_urls": ["http://geometry"], "vlm_urls": ["http://vlm"],
        "replica_backoff_s": 0.0, "tool_attempts": 3,
        # the services run in this event loop: under CPU load their work delays heartbeats, which is not under test
        "heartbeat_s": 60,
    })
    async with service_apps(data_root, vision={"oracle_profile": "perfect"}, simvlm={"profile": "perfect"}) as apps:
        router = Router(apps)
        async with api_client(create_app(tuned)) as client, running_worker(tuned, run_grounding, router):
            job_id = (await client.post("/v1/ground", json={"scene_id": "synthAcc", "query": q.description})
                      ).json()["job_id"]
            live: list[JobAccounting] = []
            while True:
                job = JobPublic.model_validate((await client.get(f"/v1/jobs/{job_id}")).json())
                if job.status.value != "running" and job.status.value != "queued":
                    break
                if job.status.value == "running":
                    live.append(job.accounting)
                await asyncio.sleep(0.05)
            job = await wait_terminal(client, job_id)
    assert job.status.value == "succeeded" and job.result is not None, job.error
    final, result = job.accounting, job.result.accounting
    assert final.by_kind == result.by_kind and final.requests_by_kind == result.requests_by_kind
    assert final.vlm == result.vlm and final.vision == result.vision
    # live while running: some snapshot already counts calls, and every snapshot is a prefix of the final count
    assert any(sum(a.by_kind.values()) for a in live)
    over = [(k, a.by_kind[k], n) for a in live for k, n in final.by_kind.items() if a.by_kind.get(k, 0) > n]
    assert not over, f"attempt {job.attempts} finished; live counts over its final ones (kind, live, final): {over[:5]}"
    # the parse request failed once at the HTTP layer and was retried: one request, one model call, one retry
    assert router.failed == 1 and router.reached[FLAKY_PATH] == 1
    assert final.http_retries == 1 and final.parse_retries == 0
    assert final.by_kind["vlm.parse-query"] == 1 and final.requests_by_kind["vlm.parse-query"] == 1
    # a batched VLM request is one request and several model calls (the fine filter's early batch, and its top-up
    # from the coarse filter's second half when the first held fewer target frames than the cap)
    assert final.requests_by_kind["vlm.scene-filter"] <= 2
    assert final.requests_by_kind["vlm.scene-filter"] < final.by_kind["vlm.scene-filter"]
    assert final.vlm.model_calls == sum(n for k, n in final.by_kind.items() if k.startswith("vlm."))
    assert 0 < final.critical_path_s <= final.model_busy_s
    assert {"coarse_filter", "ste", "total", "queue_wait"} <= set(job.timings)

