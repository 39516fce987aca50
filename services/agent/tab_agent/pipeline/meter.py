"""Every tool-service call of a job goes through `Meter.call`: cancellation check, accounting, critical-path rounds.

Putting the cancellation check here (before each model request) is what makes a cancelled job stop its model
calls within one round, whatever tool or planner is running.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from contextvars import ContextVar
from typing import Literal, TypeVar

from pydantic import BaseModel

from tab_agent.pipeline.api import JobContext
from tab_schemas.agent import JobAccounting
from tab_schemas.common import ModelAccounting

T = TypeVar("T", bound=BaseModel)
Service = Literal["vision", "geometry", "vlm"]

#: Endpoints of the tool services, one place so a renamed route is a one-line change.
VISION_SEGMENT = "/v1/segment"
VISION_SEGMENT_POINTS = "/v1/segment-points"
VISION_DETECT = "/v1/detect"
VISION_MARKS = "/v1/marks"
GEOMETRY_RECONSTRUCT = "/v1/reconstruct"
GEOMETRY_CENTROID = "/v1/centroid-complete"
GEOMETRY_BBOX = "/v1/bbox"
GEOMETRY_PROJECT = "/v1/project"
VLM_PARSE = "/v1/parse-query"
VLM_SCENE_FILTER = "/v1/scene-filter"
VLM_SCORE = "/v1/score"
VLM_VERIFY_TRACK = "/v1/verify-track"
VLM_SELECT_MARK = "/v1/select-mark"
VLM_CHAT = "/v1/chat"

#: Calls that run a model (count towards critical-path rounds); marks rendering and geometry do not.
_MODEL_PATHS = frozenset(
    {VISION_SEGMENT, VISION_SEGMENT_POINTS, VISION_DETECT, VLM_PARSE, VLM_SCENE_FILTER, VLM_SCORE,
     VLM_VERIFY_TRACK, VLM_SELECT_MARK, VLM_CHAT}
)

_in_round: ContextVar[bool] = ContextVar("tab_pipeline_in_round", default=False)


def endpoint_kind(service: Service, path: str) -> str:
    """'vlm.score', 'vision.segment-points': the key of `JobAccounting.by_kind`."""
    return f"{service}.{path.rsplit('/', 1)[-1]}"


class Meter:
    """Sums what a job's calls cost; one instance per job."""

    def __init__(self, ctx: JobContext) -> None:
        self.ctx = ctx
        self.accounting = JobAccounting()
        self.timings: dict[str, float] = {}

    async def call(self, service: Service, path: str, body: BaseModel, response: type[T]) -> T:
        """Check cancellation, call `service` and account for the answer."""
        await self.ctx.check_cancelled()
        client = getattr(self.ctx.clients, service)
        if path in _MODEL_PATHS and not _in_round.get():
            self.accounting.critical_path_rounds += 1
        out = await client.call(path, body, response)
        self._account(service, path, out)
        return out

    def _account(self, service: Service, path: str, out: BaseModel) -> None:
        acc = self.accounting
        kind = endpoint_kind(service, path)
        used = getattr(out, "accounting", None)
        calls = used.model_calls if isinstance(used, ModelAccounting) else 1
        acc.by_kind[kind] = acc.by_kind.get(kind, 0) + calls
        if service == "geometry":
            acc.geometry_calls += 1
        elif isinstance(used, ModelAccounting):
            if path == VLM_CHAT:
                acc.planner_calls += used.model_calls
            if service == "vlm":
                acc.vlm = acc.vlm + used
            else:
                acc.vision = acc.vision + used

    @contextlib.contextmanager
    def round(self) -> Iterator[None]:
        """Model calls started inside (concurrently, e.g. by `asyncio.gather`) count as one sequential round."""
        if _in_round.get():
            yield
            return
        self.accounting.critical_path_rounds += 1
        token = _in_round.set(True)
        try:
            yield
        finally:
            _in_round.reset(token)

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Add the wall time spent inside to `timings[name]`."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = round(self.timings.get(name, 0.0) + time.perf_counter() - start, 4)


__all__ = [
    "GEOMETRY_BBOX",
    "GEOMETRY_CENTROID",
    "GEOMETRY_PROJECT",
    "GEOMETRY_RECONSTRUCT",
    "VISION_DETECT",
    "VISION_MARKS",
    "VISION_SEGMENT",
    "VISION_SEGMENT_POINTS",
    "VLM_CHAT",
    "VLM_PARSE",
    "VLM_SCENE_FILTER",
    "VLM_SCORE",
    "VLM_SELECT_MARK",
    "VLM_VERIFY_TRACK",
    "Meter",
    "endpoint_kind",
]
