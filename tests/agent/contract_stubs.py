"""Stub tool services generated from the endpoint declarations (`tab_schemas.endpoints`), for the contract tests.

Each declared endpoint is served by its service's stub app at its declared path and method; the stub parses the
request with the declared request model (a body the model refuses is recorded as a contract violation and
answered 422) and answers a minimal valid instance of the declared response model, built from the request so
that the real pipeline can walk its whole path (two candidate instances per frame, so the VLM is asked for a
mark; a VLM that verifies only even frames, so the temporal expansion stops and the geometric one has frames
left). A test overrides any endpoint's answer with an edge answer: an empty instance, a 429 with Retry-After, a
503 envelope, an unparseable VLM reply or a body that is not JSON.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import httpx
from fastapi import FastAPI, Request, Response
from pydantic import BaseModel, ValidationError

from tab_schemas import geometry, vision, vlm
from tab_schemas.common import ModelAccounting
from tab_schemas.endpoints import (
    ENDPOINTS,
    GEOMETRY_BBOX,
    GEOMETRY_CENTROID_COMPLETE,
    GEOMETRY_PROJECT,
    GEOMETRY_RECONSTRUCT,
    VISION_BACKENDS,
    VISION_BOX_VIEWS,
    VISION_DETECT,
    VISION_ENCODE,
    VISION_MARKS,
    VISION_SEGMENT,
    VISION_SEGMENT_POINTS,
    VLM_CHAT,
    VLM_PARSE_QUERY,
    VLM_SCENE_FILTER,
    VLM_SCORE,
    VLM_SELECT_MARK,
    VLM_VERIFY_TRACK,
    Endpoint,
    Service,
)
from tab_sim.vlm.react_policy import PolicySettings, next_reply

#: An answer: the declared response model's instance, or a raw HTTP response (the edge answers).
Answer = BaseModel | Response
AnswerFn = Callable[[Any], Answer]
AnyEndpoint = Endpoint[Any, Any]

#: The box every stub geometry answer reports; the pipeline's result must carry exactly this box.
STUB_BOX = geometry.AABB(center=[1.0, 2.0, 0.5], size=[0.4, 0.6, 0.8],
                         corners=[[1.0 + dx * 0.2, 2.0 + dy * 0.3, 0.5 + dz * 0.4]
                                  for dx in (-1, 1) for dy in (-1, 1) for dz in (-1, 1)])
#: The two instances of the target class in every frame: the VLM picks the first (its mark id is 0).
BOXES = ([100.0, 100.0, 300.0, 300.0], [600.0, 400.0, 800.0, 700.0])
PROMPT = [200.0, 200.0]


def _model(calls: int = 1) -> ModelAccounting:
    return ModelAccounting(model_calls=calls, latency_ms=1.0)


def _instances(frame: int, with_masks: bool) -> vision.FrameInstances:
    return vision.FrameInstances(frame=frame, instances=[
        vision.Instance(id=i, score=0.9 - 0.1 * i, box_xyxy=box, area=0 if not with_masks else 40_000,
                        mask=f"cache/stub/{frame:05d}_{i}.png" if with_masks else None)
        for i, box in enumerate(BOXES)])


def segment(body: vision.SegmentRequest) -> vision.SegmentResponse:
    results = [_instances(f, not body.presence_only) for f in body.frames]
    return vision.SegmentResponse(backend="stub", model="stub", results=results, accounting=_model(len(body.frames)))


def segment_points(body: vision.SegmentPointsRequest) -> vision.SegmentPointsResponse:
    results = [vision.PointMask(frame=p.frame, score=0.9, mask=f"cache/stub/{p.frame:05d}_p.png", box_xyxy=BOXES[0],
                                area=40_000) for p in body.prompts]
    return vision.SegmentPointsResponse(backend="stub", model="stub", results=results,
                                        accounting=_model(len(body.prompts)))


def detect(body: vision.DetectRequest) -> vision.DetectResponse:
    results = [_instances(f, False) for f in body.frames]
    return vision.DetectResponse(backend="stub", model="stub", results=results, accounting=_model(len(body.frames)))


def encode(body: vision.EncodeRequest) -> vision.EncodeResponse:
    n = len(set(body.frames))
    return vision.EncodeResponse(backend="stub", model="stub", encoded=n, held=0, reusable=True,
                                 accounting=_model(1))


def box_views(body: vision.BoxViewsRequest) -> vision.BoxViewsResponse:
    return vision.BoxViewsResponse(image=body.out or "cache/stub/box_views.png", width=1296, height=968)


def marks(body: vision.MarksRequest) -> vision.MarksResponse:
    return vision.MarksResponse(image=body.out or f"cache/stub/marks_{body.frame:05d}.png", width=1296, height=968)


def backends(_: None) -> vision.BackendList:
    info = vision.BackendInfo(name="stub", kind="segment", model="stub", device="cpu", dtype="float32", ready=True)
    return vision.BackendList(data=[info], default_segment="stub", default_points=None, default_detect=None)


def reconstruct(body: geometry.ReconstructRequest) -> geometry.ReconstructResponse:
    stats = geometry.ReconstructStats(points_per_frame={m.frame: 100 for m in body.frames}, raw_points=100,
                                      after_subsample=100, after_sor=100, after_dbscan=100, extent=STUB_BOX.size,
                                      centroid=STUB_BOX.center)
    return geometry.ReconstructResponse(status="ok", cloud=body.out, stats=stats)


def centroid_complete(body: geometry.CentroidCompleteRequest) -> geometry.CentroidCompleteResponse:
    masked = {m.frame for m in body.masks}
    frames = [geometry.FrameVisibility(frame=f, visible=True, score=1.0, prompts=[PROMPT],
                                       mask_support=1.0 if f in masked else None, reason="visible")
              for f in body.frames or []]
    return geometry.CentroidCompleteResponse(status="ok", centroid=STUB_BOX.center, frames=frames,
                                             selected=[fv.frame for fv in frames][: body.options.max_frames])


def bbox(_: geometry.BBoxRequest) -> geometry.BBoxResponse:
    return geometry.BBoxResponse(status="ok", num_points=100, aabb=STUB_BOX, obb=None)


def project(body: geometry.ProjectRequest) -> geometry.ProjectResponse:
    n = len(body.points)
    return geometry.ProjectResponse(results=[
        geometry.FrameProjection(frame=f, pixels=[[10.0 + 5 * i, 20.0] for i in range(n)], depths=[1.0] * n,
                                 in_view=[True] * n, visible=[True] * n) for f in body.frames])


def parse_query(_: vlm.ParseQueryRequest) -> vlm.ParseQueryResponse:
    return vlm.ParseQueryResponse(status="ok", parsed=vlm.ParsedQuery(target_class="chair"), raw="{}",
                                  accounting=_model())


def scene_filter(body: vlm.SceneFilterRequest) -> vlm.SceneFilterResponse:
    results = [vlm.YesNoResult(frame=f.frame, status="ok", answer=True) for f in body.frames]
    return vlm.SceneFilterResponse(results=results, accounting=_model(len(body.frames)))


def score(body: vlm.ScoreRequest) -> vlm.ScoreResponse:
    results = [vlm.ScoreResult(frame=f.frame, status="ok", is_present=True, score=5.0 - 0.1 * k)
               for k, f in enumerate(body.frames)]
    return vlm.ScoreResponse(results=results, accounting=_model(len(body.frames)))


def verify_track(body: vlm.VerifyTrackRequest) -> vlm.VerifyTrackResponse:
    return vlm.VerifyTrackResponse(status="ok", answer=body.candidate.frame % 2 == 0, accounting=_model())


def select_mark(body: vlm.SelectMarkRequest) -> vlm.SelectMarkResponse:
    return vlm.SelectMarkResponse(status="ok", mark_id=body.marks[0].id, accounting=_model())


def chat(body: vlm.ChatRequest) -> vlm.ChatResponse:
    """The simulated planner's policy (it follows the skill from the observations)."""
    reply = next_reply([m.model_dump() for m in body.messages], None, PolicySettings(planner_error_rate=0.0))
    return vlm.ChatResponse(content=reply, accounting=_model())


#: The valid answer of every declared endpoint; a new declaration without one fails the contract tests.
ANSWERS: dict[AnyEndpoint, AnswerFn] = {
    VISION_SEGMENT: segment,
    VISION_SEGMENT_POINTS: segment_points,
    VISION_DETECT: detect,
    VISION_ENCODE: encode,
    VISION_MARKS: marks,
    VISION_BOX_VIEWS: box_views,
    VISION_BACKENDS: backends,
    GEOMETRY_RECONSTRUCT: reconstruct,
    GEOMETRY_CENTROID_COMPLETE: centroid_complete,
    GEOMETRY_BBOX: bbox,
    GEOMETRY_PROJECT: project,
    VLM_PARSE_QUERY: parse_query,
    VLM_SCENE_FILTER: scene_filter,
    VLM_SCORE: score,
    VLM_VERIFY_TRACK: verify_track,
    VLM_SELECT_MARK: select_mark,
    VLM_CHAT: chat,
}


# --- edge answers ----------------------------------------------------------------------------------------------


def envelope(status: int, code: str, message: str, headers: dict[str, str] | None = None) -> Response:
    """The services' error envelope `{"error": {"code", "message", "details"}}`."""
    body = json.dumps({"error": {"code": code, "message": message, "details": {}}})
    return Response(body, status_code=status, media_type="application/json", headers=headers)


def unavailable(_: object) -> Response:
    """503 with Retry-After, as a service whose model is loading or whose backend is down answers."""
    return envelope(503, "unavailable", "model loading", {"Retry-After": "0"})


def not_json(_: object) -> Response:
    """A 200 whose body is no JSON at all (a proxy's error page)."""
    return Response("<html>bad gateway</html>", status_code=200, media_type="text/html")


@dataclass
class Times:
    """Answer `first` for the first `n` calls, then the endpoint's valid answer."""

    first: AnswerFn
    then: AnswerFn
    n: int = 1
    calls: int = 0

    def __call__(self, body: Any) -> Answer:
        self.calls += 1
        return self.first(body) if self.calls <= self.n else self.then(body)


def busy(retry_after_s: float) -> AnswerFn:
    """429 with Retry-After: back-pressure of a saturated replica."""
    return lambda _: envelope(429, "busy", "too many requests", {"Retry-After": str(retry_after_s)})


# --- the stub services -----------------------------------------------------------------------------------------


@dataclass
class Stubs:
    """One stub app per tool service, each serving exactly that service's declared endpoints."""

    overrides: dict[AnyEndpoint, AnswerFn] = field(default_factory=dict)
    seen: list[AnyEndpoint] = field(default_factory=list)
    violations: list[str] = field(default_factory=list)

    def app(self, service: Service) -> FastAPI:
        app = FastAPI()
        for endpoint in ENDPOINTS:
            if endpoint.service == service:
                app.add_api_route(endpoint.path, self._handler(endpoint), methods=[endpoint.method])
        return app

    def transport(self) -> httpx.AsyncBaseTransport:
        """Routes by host (http://vision, http://geometry, http://vlm) to that service's stub app."""
        return HostTransport({s: self.app(s) for s in ("vision", "geometry", "vlm")})

    def _handler(self, endpoint: AnyEndpoint) -> Callable[[Request], Any]:
        async def handle(request: Request) -> Response:
            raw = await request.body()
            try:
                body = endpoint.request.model_validate_json(raw) if endpoint.request is not None else None
            except ValidationError as exc:
                self.violations.append(f"{endpoint.kind}: {exc}")
                return envelope(422, "invalid_request", "the request does not match the declared model")
            self.seen.append(endpoint)
            answer = self.overrides.get(endpoint, ANSWERS[endpoint])(body)
            if isinstance(answer, Response):
                return answer
            if not isinstance(answer, endpoint.response):
                self.violations.append(f"{endpoint.kind}: stub answered {type(answer).__name__}")
            return Response(answer.model_dump_json(), media_type="application/json")

        return handle

    def kinds(self) -> list[str]:
        return [e.kind for e in self.seen]


class HostTransport(httpx.AsyncBaseTransport):
    """An ASGI transport per host name."""

    def __init__(self, apps: dict[str, FastAPI]) -> None:
        self.transports = {host: httpx.ASGITransport(app=app) for host, app in apps.items()}

    async def handle_async_request(self, request: httpx.Request) -> httpx.Response:
        return await self.transports[request.url.host].handle_async_request(request)


__all__ = ["ANSWERS", "STUB_BOX", "HostTransport", "Stubs", "Times", "busy", "envelope", "not_json", "unavailable"]
