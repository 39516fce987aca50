"""One request id follows a job: the POST that submits it, the worker's lines, every tool call and the services'
log lines all carry it (`X-Request-Id`; tab_common.logging binds it)."""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Iterator

import httpx
import pytest
from fastapi import APIRouter, Request

from tab_agent.config import Settings
from tab_agent.main import create_app
from tab_agent.pipeline.context import JobContext
from tab_common.app import build_app
from tab_common.logging import REQUEST_ID_HEADER, handler
from tab_schemas.agent import GroundRequest, GroundResult
from tab_schemas.vision import MarksRequest, MarksResponse
from tests.agent.helpers import a_result, api_client, running_worker, wait_terminal

SEEN: list[str | None] = []


def _stub_service() -> httpx.ASGITransport:
    """A tool service built like the real ones (`build_app`), answering one route and noting the header."""
    router = APIRouter(prefix="/v1")

    @router.post("/marks", response_model=MarksResponse)
    async def marks(body: MarksRequest, request: Request) -> MarksResponse:
        SEEN.append(request.headers.get(REQUEST_ID_HEADER))
        return MarksResponse(image="cache/marks.png", width=4, height=4)

    return httpx.ASGITransport(app=build_app(service="stub-vision", version="0", routers=[router]))


async def two_tool_calls(request: GroundRequest, ctx: JobContext) -> GroundResult:
    for _ in range(2):
        await ctx.clients.vision.call("/v1/marks", MarksRequest(scene_id=request.scene_id, frame=0, marks=[]),
                                      MarksResponse)
    return a_result()


@pytest.fixture
def log_lines() -> Iterator[io.StringIO]:
    """Every log line of this process, as the services format them (the context is read at emit time)."""
    out = io.StringIO()
    root = logging.getLogger()
    installed, level = handler("test", out), root.level
    root.addHandler(installed)
    root.setLevel(logging.INFO)
    yield out
    root.removeHandler(installed)
    root.setLevel(level)


async def test_a_jobs_tool_calls_carry_its_request_id_and_the_service_logs_it(
    settings: Settings, scene_id: str, log_lines: io.StringIO
) -> None:
    SEEN.clear()
    tuned = settings.model_copy(update={"vision_urls": ["http://vision"], "heartbeat_s": 60})
    async with api_client(create_app(tuned)) as client, running_worker(tuned, two_tool_calls, _stub_service()):
        posted = await client.post("/v1/ground", json={"scene_id": scene_id, "query": "the chair"},
                                   headers={REQUEST_ID_HEADER: "req-7f3a"})
        assert posted.headers[REQUEST_ID_HEADER] == "req-7f3a"
        job = await wait_terminal(client, posted.json()["job_id"])
    assert job.status.value == "succeeded"
    assert SEEN == ["req-7f3a", "req-7f3a"]
    lines = [json.loads(line) for line in log_lines.getvalue().splitlines()]
    served = [ln for ln in lines if ln.get("service") == "stub-vision" and ln.get("route") == "/v1/marks"]
    assert len(served) == 2 and {ln["request_id"] for ln in served} == {"req-7f3a"}
    assert all(ln["job_id"] == job.job_id for ln in served)
    moves = {ln["to"]: ln["request_id"] for ln in lines if ln.get("job_id") == job.job_id and "to" in ln}
    assert moves == {"queued": "req-7f3a", "running": "req-7f3a", "succeeded": "req-7f3a"}


async def test_a_request_id_that_is_not_a_plain_token_is_replaced(client: httpx.AsyncClient) -> None:
    answer = await client.get("/healthz", headers={REQUEST_ID_HEADER: "evil\nline"})
    assert answer.headers[REQUEST_ID_HEADER] != "evil\nline" and len(answer.headers[REQUEST_ID_HEADER]) == 32
    kept = await client.get("/healthz", headers={REQUEST_ID_HEADER: "abc-123"})
    assert kept.headers[REQUEST_ID_HEADER] == "abc-123"
