"""Contract tests: every declared endpoint (`tab_schemas.endpoints`) is what its service serves, and the real
pipeline (`run_grounding` through the agent's real HTTP clients) against stub services generated from the same
declarations, answering valid model instances or edge answers: empty instances, 429 with Retry-After, 503,
unparseable VLM replies, a body that is not JSON. Nothing here skips: a service or pipeline that does not
import fails the test."""

from __future__ import annotations

import ast
import importlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi import FastAPI
from PIL import Image
from pydantic import BaseModel

import tab_agent
from tab_agent.clients import ToolClientPool
from tab_agent.config import Settings
from tab_agent.main import create_app

# The pipeline's public entry points: the one import to change should the pipeline package move.
from tab_agent.pipeline import PipelineFailure, ToolCallError, run_grounding
from tab_scenes.store import save_scene
from tab_schemas import endpoints
from tab_schemas.agent import GroundOptions, GroundRequest, GroundResult
from tab_schemas.endpoints import ENDPOINTS, Endpoint, Service
from tab_schemas.errors import ABORT_CODES, FailureCode
from tab_schemas.scene import FrameRecord, Intrinsics, SceneModel
from tab_schemas.vlm import ChatResponse, ParseQueryResponse, ScoreResponse, SelectMarkResponse
from tests.agent.contract_stubs import (
    ANSWERS,
    STUB_BOX,
    Stubs,
    Times,
    busy,
    envelope,
    not_json,
    unavailable,
)
from tests.agent.helpers import api_client, isolated_settings, running_worker, wait_terminal
from tests.agent.pipeline.stack import FakeContext

APPS: dict[Service, str] = {"vision": "tab_vision.main", "geometry": "tab_geometry.main", "vlm": "tab_vlm.main"}
#: Declared endpoints the pipeline never calls, and why: the contract test of their route still applies.
NOT_CALLED_BY_THE_PIPELINE = {endpoints.VISION_BACKENDS: "operators' view of the loaded backends"}
SCENE = "contract_scene"
FRAMES = 12


# --- the declarations against the services' routes -------------------------------------------------------------


@pytest.fixture(scope="module")
def openapi() -> dict[str, dict[str, Any]]:
    """Each tool service's OpenAPI document, from its app factory in-process (no lifespan, no models)."""
    docs = {}
    for service, module in APPS.items():
        factory: Callable[[], FastAPI] = importlib.import_module(module).create_app
        docs[service] = factory().openapi()
    return docs


def _schema_name(content: dict[str, Any]) -> str:
    ref = str(content["application/json"]["schema"]["$ref"])
    return ref.rsplit("/", 1)[-1].removesuffix("-Input").removesuffix("-Output")


def _properties(model: type[BaseModel]) -> set[str]:
    return {field.alias or name for name, field in model.model_fields.items()}


@pytest.mark.parametrize("endpoint", ENDPOINTS, ids=[e.kind for e in ENDPOINTS])
def test_declared_endpoint_is_served_with_its_models(openapi: dict[str, dict[str, Any]],
                                                     endpoint: Endpoint[Any, Any]) -> None:
    doc = openapi[endpoint.service]
    method = endpoint.method.lower()
    assert endpoint.path in doc["paths"] and method in doc["paths"][endpoint.path], sorted(doc["paths"])
    operation = doc["paths"][endpoint.path][method]
    components = doc["components"]["schemas"]
    pairs: list[tuple[dict[str, Any], type[BaseModel]]] = [(operation["responses"]["200"]["content"],
                                                            endpoint.response)]
    if endpoint.request is None:
        assert "requestBody" not in operation
    else:
        pairs.append((operation["requestBody"]["content"], endpoint.request))
    for content, model in pairs:
        name = _schema_name(content)
        assert name == model.__name__
        schema = components.get(name) or components.get(f"{name}-Input") or components[f"{name}-Output"]
        assert set(schema["properties"]) == _properties(model)


@pytest.mark.parametrize("service", list(APPS))
def test_every_versioned_route_of_a_service_is_declared(openapi: dict[str, dict[str, Any]], service: Service) -> None:
    served = {(path, method.upper()) for path, ops in openapi[service]["paths"].items()
              if path.startswith(endpoints.API_PREFIX) for method in ops}
    assert served == {(e.path, e.method) for e in ENDPOINTS if e.service == service}


def test_every_declared_endpoint_has_a_stub_answer() -> None:
    """A new declaration needs its valid answer in tests/agent/contract_stubs.py (and a pipeline case below)."""
    assert set(ANSWERS) == set(ENDPOINTS)


# --- the real pipeline against the stub services ---------------------------------------------------------------


def _scene(data_root: Path) -> None:
    """A registered scene of FRAMES posed, valid frames with small colour images (the box picture reads them)."""
    color = Intrinsics(fx=1000, fy=1000, cx=648, cy=484, width=1296, height=968)
    depth = Intrinsics(fx=500, fy=500, cx=320, cy=240, width=640, height=480)
    folder = data_root / "scenes" / SCENE
    folder.mkdir(parents=True, exist_ok=True)
    pose = np.eye(4).tolist()
    for i in range(FRAMES):
        Image.new("RGB", (64, 48), (i * 20, 100, 50)).save(folder / f"{i:05d}.jpg")
    frames = [FrameRecord(index=i, name=f"{i:05d}", color=f"scenes/{SCENE}/{i:05d}.jpg",
                          depth=f"scenes/{SCENE}/{i:05d}.png", pose_c2w=pose, valid=True) for i in range(FRAMES)]
    save_scene(data_root, SceneModel(scene_id=SCENE, layout="tab", source=f"scenes/{SCENE}", depth_scale=1000,
                                     color_intrinsics=color, depth_intrinsics=depth, axis_alignment=pose,
                                     frames=frames))


def _settings(data_root: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {"vision_urls": ["http://vision"], "geometry_urls": ["http://geometry"],
                              "vlm_urls": ["http://vlm"], "tool_attempts": 3, "replica_backoff_s": 0.0,
                              "tool_busy_wait_s": 10.0}
    return isolated_settings("redis://unused.invalid:6379", data_root, **{**values, **overrides})


async def _ground(data_root: Path, stubs: Stubs, job: str = "c1", settings: Settings | None = None,
                  **options: Any) -> tuple[GroundResult, FakeContext]:
    """The real `run_grounding`, its tool calls through the agent's real pooled clients to the stubs."""
    pool = ToolClientPool(settings or _settings(data_root), transport=stubs.transport())
    ctx = FakeContext(job_id=job, data_root=data_root, clients=pool.bind(job))
    try:
        request = GroundRequest(scene_id=SCENE, query="the chair by the window", options=GroundOptions(**options))
        return await run_grounding(request, ctx), ctx
    finally:
        await pool.aclose()
        assert not stubs.violations, stubs.violations


@pytest.fixture
def scene_root(data_root: Path) -> Path:
    _scene(data_root)
    return data_root


async def test_the_pipeline_calls_every_declared_endpoint_and_returns_the_stub_box(scene_root: Path) -> None:
    """Skill planner (segmenting and detecting coarse filters) and ReAct planner: together every endpoint."""
    seen: set[Endpoint[Any, Any]] = set()
    results = []
    for job, options in (("skill", {}), ("detect", {"coarse": "detect"}), ("react", {"planner": "react"})):
        stubs = Stubs()
        result, _ = await _ground(scene_root, stubs, job, **options)
        results.append(result)
        seen |= set(stubs.seen)
    assert all(r.aabb == STUB_BOX for r in results)
    assert results[0].stages_run == results[2].stages_run  # the ReAct policy follows the skill
    skill = results[0]
    assert skill.reference_frame is not None and skill.mark_id == 0
    assert skill.ste_frames and skill.mge_frames, "temporal and geometric expansion both ran"
    assert "box_views" in skill.artifacts
    assert seen == set(ENDPOINTS) - set(NOT_CALLED_BY_THE_PIPELINE), sorted(e.kind for e in seen)


async def test_empty_instances_in_every_frame_fail_cleanly_no_target_frames(scene_root: Path) -> None:
    empty = {endpoints.VISION_SEGMENT: lambda body: endpoints.VISION_SEGMENT.response(
        backend="stub", model="stub", results=[{"frame": f, "instances": []} for f in body.frames],
        accounting={"model_calls": 1})}
    stubs = Stubs(overrides=empty)
    with pytest.raises(PipelineFailure) as err:
        await _ground(scene_root, stubs)
    assert err.value.code == "no_target_frames"
    # the threshold ladder was walked before giving up, and no later stage ran
    assert len([k for k in stubs.kinds() if k == "vision.segment"]) > 1
    assert set(stubs.kinds()) - {"vision.encode"} == {"vlm.parse-query", "vision.segment"}  # encode: a prefetch


async def test_empty_box_fails_cleanly_empty_reconstruction(scene_root: Path) -> None:
    empty = {endpoints.GEOMETRY_BBOX: lambda _: endpoints.GEOMETRY_BBOX.response(
        status="empty", reason="no points", num_points=0, aabb=None, obb=None)}
    with pytest.raises(PipelineFailure) as err:
        await _ground(scene_root, Stubs(overrides=empty))
    assert err.value.code == "empty_reconstruction"


async def test_unparseable_query_parse_fails_cleanly_query_unparseable(scene_root: Path) -> None:
    reply = {endpoints.VLM_PARSE_QUERY: lambda _: ParseQueryResponse(
        status="unparseable", parsed=None, raw="I think it is a chair?", accounting={"model_calls": 2, "retries": 1})}
    stubs = Stubs(overrides=reply)
    with pytest.raises(PipelineFailure) as err:
        await _ground(scene_root, stubs)
    assert err.value.code == "query_unparseable" and err.value.details == {"raw": "I think it is a chair?"}
    assert stubs.kinds() == ["vlm.parse-query"]


async def test_unparseable_mark_choice_in_every_view_fails_cleanly_no_reference_view(scene_root: Path) -> None:
    reply = {endpoints.VLM_SELECT_MARK: lambda _: SelectMarkResponse(
        status="unparseable", mark_id=None, raw="the second one, maybe", accounting={"model_calls": 2})}
    with pytest.raises(PipelineFailure) as err:
        await _ground(scene_root, Stubs(overrides=reply))
    assert err.value.code == "no_reference_view" and err.value.details and err.value.details["tried"]


async def test_unparseable_scores_still_ground_on_the_detector_order(scene_root: Path) -> None:
    """Scores the VLM could not give count 0: the frames are ranked by the segmenter's scores instead."""
    reply = {endpoints.VLM_SCORE: lambda body: ScoreResponse(
        results=[{"frame": f.frame, "status": "unparseable", "is_present": None, "raw": "??"} for f in body.frames],
        accounting={"model_calls": len(body.frames)})}
    result, _ = await _ground(scene_root, Stubs(overrides=reply))
    assert result.aabb == STUB_BOX and result.reference_frame is not None


async def test_unparseable_track_verifications_stop_the_temporal_expansion_only(scene_root: Path) -> None:
    """A verification the VLM could not answer is a NO: no frame joins the track, the box still comes (MGE)."""
    reply = {endpoints.VLM_VERIFY_TRACK: lambda _: endpoints.VLM_VERIFY_TRACK.response(
        status="unparseable", answer=None, raw="hmm", accounting={"model_calls": 2})}
    stubs = Stubs(overrides=reply)
    result, _ = await _ground(scene_root, stubs)
    assert "vlm.verify-track" in stubs.kinds() and result.aabb == STUB_BOX
    assert result.reference_frame is not None and set(result.ste_frames) <= {result.reference_frame}


async def test_rejected_fine_filter_reverts_to_the_coarse_frames(scene_root: Path) -> None:
    reply = {endpoints.VLM_SCENE_FILTER: lambda body: endpoints.VLM_SCENE_FILTER.response(
        results=[{"frame": f.frame, "status": "ok", "answer": False} for f in body.frames],
        accounting={"model_calls": 1})}
    result, _ = await _ground(scene_root, Stubs(overrides=reply))
    assert "fine_filter_empty:reverted_to_coarse" in result.fallbacks and result.aabb == STUB_BOX


async def test_malformed_planner_replies_end_at_the_step_bound(scene_root: Path) -> None:
    reply = {endpoints.VLM_CHAT: lambda _: ChatResponse(content="I am not sure what to do.",
                                                         accounting={"model_calls": 1})}
    stubs = Stubs(overrides=reply)
    with pytest.raises(PipelineFailure) as err:
        await _ground(scene_root, stubs, planner="react", max_steps=3)
    assert err.value.code == "max_steps_reached" and stubs.kinds() == ["vlm.chat"] * 3


async def test_429_with_retry_after_is_waited_out_and_the_job_succeeds(scene_root: Path) -> None:
    """Back-pressure is honoured (Retry-After), not counted as a failure: 4 busy answers with 3 attempts."""
    busy_score = Times(first=busy(0.2), then=ANSWERS[endpoints.VLM_SCORE], n=4)
    stubs = Stubs(overrides={endpoints.VLM_SCORE: busy_score})
    start = time.perf_counter()
    result, _ = await _ground(scene_root, stubs, settings=_settings(scene_root, replica_backoff_max_s=5.0))
    assert result.aabb == STUB_BOX
    assert busy_score.calls == 5 and time.perf_counter() - start >= 4 * 0.2
    assert result.accounting.http_retries >= 4


async def test_429_beyond_the_busy_wait_fails_as_a_retryable_tool_error(scene_root: Path) -> None:
    stubs = Stubs(overrides={endpoints.VISION_SEGMENT: busy(0.2)})
    with pytest.raises(ToolCallError) as err:
        await _ground(scene_root, stubs, settings=_settings(scene_root, tool_busy_wait_s=0.5))
    assert err.value.status == 429 and err.value.retryable and err.value.code == "busy"


async def test_a_transient_503_is_retried_on_the_same_call(scene_root: Path) -> None:
    flaky = Times(first=unavailable, then=ANSWERS[endpoints.GEOMETRY_RECONSTRUCT], n=1)
    result, _ = await _ground(scene_root, Stubs(overrides={endpoints.GEOMETRY_RECONSTRUCT: flaky}))
    assert result.aabb == STUB_BOX and result.accounting.http_retries >= 1


@pytest.mark.parametrize("endpoint", [endpoints.VISION_SEGMENT, endpoints.VISION_MARKS,
                                      endpoints.GEOMETRY_RECONSTRUCT, endpoints.VLM_PARSE_QUERY,
                                      endpoints.GEOMETRY_BBOX], ids=lambda e: e.kind)
async def test_a_lasting_503_raises_a_retryable_tool_error_after_the_attempts(
    scene_root: Path, endpoint: Endpoint[Any, Any]
) -> None:
    stubs = Stubs(overrides={endpoint: unavailable})
    with pytest.raises(ToolCallError) as err:
        await _ground(scene_root, stubs)
    assert err.value.status == 503 and err.value.retryable and err.value.path == endpoint.path
    assert stubs.kinds().count(endpoint.kind) == 3  # tool_attempts


async def test_a_4xx_envelope_is_not_retried_and_keeps_its_code(scene_root: Path) -> None:
    missing = {endpoints.VISION_SEGMENT: lambda _: envelope(404, "scene_not_found", "scene not found: x")}
    stubs = Stubs(overrides=missing)
    with pytest.raises(ToolCallError) as err:
        await _ground(scene_root, stubs)
    assert (err.value.status, err.value.code, err.value.retryable) == (404, "scene_not_found", False)
    assert stubs.kinds().count("vision.segment") == 1


async def test_an_answer_that_is_not_json_is_an_invalid_response(scene_root: Path) -> None:
    stubs = Stubs(overrides={endpoints.VLM_PARSE_QUERY: not_json})
    with pytest.raises(ToolCallError) as err:
        await _ground(scene_root, stubs)
    assert err.value.code == "invalid_response" and not err.value.retryable


# --- the agent (API + worker) with the real pipeline against the stubs ------------------------------------------


def _with_stub_transport(monkeypatch: pytest.MonkeyPatch, stubs: Stubs) -> None:
    """Route the worker's tool clients to the stub apps in-process."""
    original = ToolClientPool.__init__

    def init(self: ToolClientPool, settings: Settings, transport: httpx.AsyncBaseTransport | None = None) -> None:
        original(self, settings, transport or stubs.transport())

    monkeypatch.setattr(ToolClientPool, "__init__", init)


@pytest.mark.parametrize("outage", [False, True], ids=["contract-answers", "503-outage"])
async def test_agent_runs_the_real_pipeline_against_the_stub_services(
    settings: Settings, data_root: Path, monkeypatch: pytest.MonkeyPatch, outage: bool
) -> None:
    _scene(data_root)
    stubs = Stubs(overrides={endpoints.VLM_PARSE_QUERY: unavailable} if outage else {})
    _with_stub_transport(monkeypatch, stubs)
    tuned = settings.model_copy(update={"max_attempts": 2, "tool_attempts": 2, "replica_backoff_s": 0.0,
                                        "vision_urls": ["http://vision"], "geometry_urls": ["http://geometry"],
                                        "vlm_urls": ["http://vlm"]})
    async with api_client(create_app(tuned)) as client, running_worker(tuned, run_grounding):
        answer = await client.post("/v1/ground", json={"scene_id": SCENE, "query": "the chair by the window"})
        job = await wait_terminal(client, answer.json()["job_id"], timeout_s=60)
    assert not stubs.violations, stubs.violations
    if outage:
        assert job.status.value == "failed" and job.error is not None and job.error.code == "tool_unavailable"
        # two attempts of two tries each; each attempt's encode-ahead (a prefetch) may also have gone out
        assert job.attempts == 2 and [k for k in stubs.kinds() if k != "vision.encode"] == ["vlm.parse-query"] * 4
    else:
        assert job.status.value == "succeeded", job.error
        assert job.result is not None and job.result.aabb == STUB_BOX
        assert job.accounting.by_kind["vlm.parse-query"] == 1 and job.accounting.geometry_calls > 0


# --- failure codes ---------------------------------------------------------------------------------------------


def _literal_failure_codes() -> set[str]:
    """Every code the agent's source raises a `PipelineFailure` with as a string literal."""
    codes = set()
    for path in Path(tab_agent.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None))
                    == "PipelineFailure" and node.args and isinstance(node.args[0], ast.Constant)):
                codes.add(str(node.args[0].value))
    return codes


def test_every_failure_code_the_agent_raises_is_declared() -> None:
    raised = _literal_failure_codes()
    assert raised and raised <= set(FailureCode), raised - set(FailureCode)
    assert set(FailureCode) >= ABORT_CODES
