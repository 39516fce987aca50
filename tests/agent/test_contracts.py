"""Contract tests: every tool call the pipeline makes exists in that service's OpenAPI with our shared models,
and the agent (API + worker) against stubbed tool services answering the contract models or 503."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.responses import JSONResponse
from pydantic import BaseModel

from tab_agent.config import Settings
from tab_agent.main import create_app
from tab_agent.pipeline import endpoints
from tab_agent.pipeline.context import JobContext
from tab_agent.pipeline.meter import Meter
from tab_schemas import geometry, vision, vlm
from tab_schemas.agent import GroundRequest, GroundResult
from tab_schemas.common import ModelAccounting
from tests.agent.helpers import a_result, api_client, running_worker, wait_terminal

# (service, path, request model, response model): what `tab_agent.pipeline` sends and parses.
CALLS: list[tuple[str, str, type[BaseModel], type[BaseModel]]] = [
    ("vision", endpoints.VISION_SEGMENT, vision.SegmentRequest, vision.SegmentResponse),
    ("vision", endpoints.VISION_SEGMENT_POINTS, vision.SegmentPointsRequest, vision.SegmentPointsResponse),
    ("vision", endpoints.VISION_DETECT, vision.DetectRequest, vision.DetectResponse),
    ("vision", endpoints.VISION_MARKS, vision.MarksRequest, vision.MarksResponse),
    ("geometry", endpoints.GEOMETRY_RECONSTRUCT, geometry.ReconstructRequest, geometry.ReconstructResponse),
    ("geometry", endpoints.GEOMETRY_CENTROID, geometry.CentroidCompleteRequest, geometry.CentroidCompleteResponse),
    ("geometry", endpoints.GEOMETRY_BBOX, geometry.BBoxRequest, geometry.BBoxResponse),
    ("geometry", endpoints.GEOMETRY_PROJECT, geometry.ProjectRequest, geometry.ProjectResponse),
    ("vlm", endpoints.VLM_PARSE, vlm.ParseQueryRequest, vlm.ParseQueryResponse),
    ("vlm", endpoints.VLM_SCENE_FILTER, vlm.SceneFilterRequest, vlm.SceneFilterResponse),
    ("vlm", endpoints.VLM_SCORE, vlm.ScoreRequest, vlm.ScoreResponse),
    ("vlm", endpoints.VLM_VERIFY_TRACK, vlm.VerifyTrackRequest, vlm.VerifyTrackResponse),
    ("vlm", endpoints.VLM_SELECT_MARK, vlm.SelectMarkRequest, vlm.SelectMarkResponse),
    ("vlm", endpoints.VLM_CHAT, vlm.ChatRequest, vlm.ChatResponse),
]
APPS = {"vision": "tab_vision.main", "geometry": "tab_geometry.main", "vlm": "tab_vlm.main"}


@pytest.fixture(scope="module")
def openapi() -> dict[str, dict[str, Any]]:
    """Each tool service's OpenAPI document, from its app factory in-process (no lifespan, no models)."""
    docs = {}
    for service, module in APPS.items():
        try:
            factory: Callable[[], FastAPI] = importlib.import_module(module).create_app
        except (ImportError, AttributeError):
            pytest.skip(f"{module}.create_app has not landed yet")
        docs[service] = factory().openapi()
    return docs


def _schema_name(content: dict[str, Any]) -> str:
    ref = str(content["application/json"]["schema"]["$ref"])
    return ref.rsplit("/", 1)[-1].removesuffix("-Input").removesuffix("-Output")


def _properties(model: type[BaseModel]) -> set[str]:
    return {field.alias or name for name, field in model.model_fields.items()}


@pytest.mark.parametrize(("service", "path", "request_model", "response_model"), CALLS,
                         ids=[f"{s}{p}" for s, p, _, _ in CALLS])
def test_pipeline_call_is_in_the_service_openapi(
    openapi: dict[str, dict[str, Any]], service: str, path: str, request_model: type[BaseModel],
    response_model: type[BaseModel],
) -> None:
    doc = openapi[service]
    assert path in doc["paths"] and "post" in doc["paths"][path], sorted(doc["paths"])
    operation = doc["paths"][path]["post"]
    components = doc["components"]["schemas"]
    for content, model in ((operation["requestBody"]["content"], request_model),
                           (operation["responses"]["200"]["content"], response_model)):
        name = _schema_name(content)
        assert name == model.__name__
        schema = components.get(name) or components.get(f"{name}-Input") or components[f"{name}-Output"]
        assert set(schema["properties"]) == _properties(model)


# --- the agent against stubbed tool services -------------------------------------------------------------


def _stubs(outage: bool) -> tuple[FastAPI, list[str]]:
    """One app standing in for all three services: contract answers, or 503 envelopes during an outage."""
    app = FastAPI()
    seen: list[str] = []

    @app.post("/v1/parse-query")
    async def parse(body: vlm.ParseQueryRequest) -> Any:
        seen.append("/v1/parse-query")
        if outage:
            envelope = {"error": {"code": "unavailable", "message": "model loading", "details": {}}}
            return JSONResponse(envelope, status_code=503)
        answer = vlm.ParseQueryResponse(status="ok", parsed=None, raw="{}", accounting=ModelAccounting(model_calls=1))
        return answer.model_dump(mode="json")

    @app.post("/v1/bbox")
    async def bbox(body: geometry.BBoxRequest) -> Any:
        seen.append("/v1/bbox")
        answer = geometry.BBoxResponse(status="empty", aabb=None, obb=None, num_points=0, reason="stub")
        return answer.model_dump(mode="json")

    return app, seen


async def stub_path_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    """The pipeline's call path through the real clients and the Meter: a VLM call, then a geometry call."""
    acc = Meter(ctx)
    await ctx.set_stage("think", 0.2)
    await acc.call("vlm", endpoints.VLM_PARSE, vlm.ParseQueryRequest(query=request.query), vlm.ParseQueryResponse)
    await ctx.set_stage("build", 0.7)
    await acc.call("geometry", endpoints.GEOMETRY_BBOX, geometry.BBoxRequest(cloud="jobs/x/cloud.ply"),
                   geometry.BBoxResponse)
    await acc.report()
    return a_result()


def _with_stub_transport(monkeypatch: pytest.MonkeyPatch, app: FastAPI) -> None:
    """Route the worker's tool clients to the stub app in-process."""
    from tab_agent.clients import tools

    original = tools.ToolClientPool.__init__

    def init(self: tools.ToolClientPool, settings: Settings, transport: httpx.AsyncBaseTransport | None = None) -> None:
        original(self, settings, transport or httpx.ASGITransport(app=app))

    monkeypatch.setattr(tools.ToolClientPool, "__init__", init)


@pytest.mark.parametrize("outage", [False, True], ids=["contract-answers", "503-outage"])
async def test_agent_against_stubbed_tool_services(
    settings: Settings, scene_id: str, data_root: Path, monkeypatch: pytest.MonkeyPatch, outage: bool
) -> None:
    app, seen = _stubs(outage)
    _with_stub_transport(monkeypatch, app)
    tuned = settings.model_copy(update={"max_attempts": 2, "tool_attempts": 2, "replica_backoff_s": 0.0,
                                        "vision_urls": ["http://stub"], "geometry_urls": ["http://stub"],
                                        "vlm_urls": ["http://stub"]})
    async with api_client(create_app(tuned)) as client, running_worker(tuned, stub_path_pipeline):
        job_id = (await client.post("/v1/ground", json={"scene_id": scene_id, "query": "the chair"})).json()["job_id"]
        job = await wait_terminal(client, job_id, timeout_s=30)
    if outage:
        assert job.status.value == "failed" and job.error is not None and job.error.code == "tool_unavailable"
        assert job.attempts == 2 and seen == ["/v1/parse-query"] * 4, seen
    else:
        assert job.status.value == "succeeded", job.error
        assert seen == ["/v1/parse-query", "/v1/bbox"]
        assert job.accounting.by_kind == {"vlm.parse-query": 1, "geometry.bbox": 1}
