"""Every endpoint of the tool services, declared once: service, method, path, request and response model.

The service's router takes path, method and response model from here (`tab_common.routes.declared_route`), the
agent's client sends and parses through the same declaration (`ServiceClient.send`), and the contract tests
(tests/agent/test_contracts.py) check both ends against it, so a renamed route or a changed model is one edit
here. The pairing follows vLLM's entrypoints, where `protocol.py` holds the models and the router only serves
them. docs/architecture.md#endpoint-declarations says how to add one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

from pydantic import BaseModel

from tab_schemas import API_VERSION, geometry, vision, vlm

#: The prefix of every versioned route, the agent's own included.
API_PREFIX = f"/{API_VERSION}"

Service = Literal["vision", "geometry", "vlm"]
Method = Literal["GET", "POST"]

RequestT = TypeVar("RequestT", bound=BaseModel, covariant=True)
ResponseT = TypeVar("ResponseT", bound=BaseModel, covariant=True)


@dataclass(frozen=True)
class Endpoint(Generic[RequestT, ResponseT]):
    """One route of a tool service; `request` is None for a GET without a body."""

    service: Service
    method: Method
    #: The path under `API_PREFIX`, e.g. "/segment".
    route: str
    request: type[RequestT] | None
    response: type[ResponseT]
    #: Whether a call runs a model (and so counts towards the job's critical path); rendering and geometry do not.
    runs_model: bool

    @property
    def path(self) -> str:
        """The full path, e.g. "/v1/segment"."""
        return f"{API_PREFIX}{self.route}"

    @property
    def kind(self) -> str:
        """'vision.segment-points': the key of `JobAccounting.by_kind`."""
        return f"{self.service}.{self.route.removeprefix('/')}"


VISION_SEGMENT = Endpoint("vision", "POST", "/segment", vision.SegmentRequest, vision.SegmentResponse, True)
VISION_SEGMENT_POINTS = Endpoint(
    "vision", "POST", "/segment-points", vision.SegmentPointsRequest, vision.SegmentPointsResponse, True
)
VISION_DETECT = Endpoint("vision", "POST", "/detect", vision.DetectRequest, vision.DetectResponse, True)
VISION_ENCODE = Endpoint("vision", "POST", "/encode", vision.EncodeRequest, vision.EncodeResponse, True)
VISION_MARKS = Endpoint("vision", "POST", "/marks", vision.MarksRequest, vision.MarksResponse, False)
VISION_BOX_VIEWS = Endpoint("vision", "POST", "/box-views", vision.BoxViewsRequest, vision.BoxViewsResponse, False)
VISION_BACKENDS: Endpoint[BaseModel, vision.BackendList] = Endpoint(
    "vision", "GET", "/backends", None, vision.BackendList, False
)

GEOMETRY_RECONSTRUCT = Endpoint(
    "geometry", "POST", "/reconstruct", geometry.ReconstructRequest, geometry.ReconstructResponse, False
)
GEOMETRY_CENTROID_COMPLETE = Endpoint(
    "geometry", "POST", "/centroid-complete", geometry.CentroidCompleteRequest, geometry.CentroidCompleteResponse,
    False,
)
GEOMETRY_BBOX = Endpoint("geometry", "POST", "/bbox", geometry.BBoxRequest, geometry.BBoxResponse, False)
GEOMETRY_PROJECT = Endpoint("geometry", "POST", "/project", geometry.ProjectRequest, geometry.ProjectResponse, False)

VLM_PARSE_QUERY = Endpoint("vlm", "POST", "/parse-query", vlm.ParseQueryRequest, vlm.ParseQueryResponse, True)
VLM_SCENE_FILTER = Endpoint("vlm", "POST", "/scene-filter", vlm.SceneFilterRequest, vlm.SceneFilterResponse, True)
VLM_SCORE = Endpoint("vlm", "POST", "/score", vlm.ScoreRequest, vlm.ScoreResponse, True)
VLM_VERIFY_TRACK = Endpoint("vlm", "POST", "/verify-track", vlm.VerifyTrackRequest, vlm.VerifyTrackResponse, True)
VLM_SELECT_MARK = Endpoint("vlm", "POST", "/select-mark", vlm.SelectMarkRequest, vlm.SelectMarkResponse, True)
VLM_CHAT = Endpoint("vlm", "POST", "/chat", vlm.ChatRequest, vlm.ChatResponse, True)

#: Every declared endpoint, per service and in all.
VISION_ENDPOINTS = (VISION_SEGMENT, VISION_SEGMENT_POINTS, VISION_DETECT, VISION_ENCODE, VISION_MARKS,
                    VISION_BOX_VIEWS, VISION_BACKENDS)
GEOMETRY_ENDPOINTS = (GEOMETRY_RECONSTRUCT, GEOMETRY_CENTROID_COMPLETE, GEOMETRY_BBOX, GEOMETRY_PROJECT)
VLM_ENDPOINTS = (VLM_PARSE_QUERY, VLM_SCENE_FILTER, VLM_SCORE, VLM_VERIFY_TRACK, VLM_SELECT_MARK, VLM_CHAT)
ENDPOINTS: tuple[Endpoint[BaseModel, BaseModel], ...] = (*VISION_ENDPOINTS, *GEOMETRY_ENDPOINTS, *VLM_ENDPOINTS)


def endpoints_of(service: Service) -> tuple[Endpoint[BaseModel, BaseModel], ...]:
    """The declared endpoints of one service, in declaration order."""
    return tuple(e for e in ENDPOINTS if e.service == service)


__all__ = [
    "API_PREFIX",
    "ENDPOINTS",
    "GEOMETRY_BBOX",
    "GEOMETRY_CENTROID_COMPLETE",
    "GEOMETRY_ENDPOINTS",
    "GEOMETRY_PROJECT",
    "GEOMETRY_RECONSTRUCT",
    "VISION_BACKENDS",
    "VISION_BOX_VIEWS",
    "VISION_DETECT",
    "VISION_ENCODE",
    "VISION_ENDPOINTS",
    "VISION_MARKS",
    "VISION_SEGMENT",
    "VISION_SEGMENT_POINTS",
    "VLM_CHAT",
    "VLM_ENDPOINTS",
    "VLM_PARSE_QUERY",
    "VLM_SCENE_FILTER",
    "VLM_SCORE",
    "VLM_SELECT_MARK",
    "VLM_VERIFY_TRACK",
    "Endpoint",
    "Method",
    "Service",
    "endpoints_of",
]
