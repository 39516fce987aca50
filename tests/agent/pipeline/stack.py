"""The real vision (oracle), geometry and vlm-proxy apps in process, the proxy pointed at the simulated VLM app.

`ToolClients` here post over `httpx.ASGITransport`, so the pipeline is tested against the services' real routes,
contracts and error envelopes without ports or processes.
"""

from __future__ import annotations

import contextlib
import json
import shutil
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import httpx
from fastapi import FastAPI
from pydantic import BaseModel

from tab_agent.pipeline.context import CallHook, CallRecord, JobCancelled, ToolCallError
from tab_scenes.boxes import iou_3d_many
from tab_schemas.agent import JobAccounting
from tab_schemas.geometry import AABB
from tab_schemas.groundtruth import GroundTruth, ReferringQuery
from tests.utils.grants import grant_headers
from tests.utils.synthetic import register_synthetic_scene

T = TypeVar("T", bound=BaseModel)


class AsgiServiceClient:
    """`ToolServiceClient` over an in-process app; counts calls per path, logs (path, request body) and the
    most requests of a path that were ever in flight at once."""

    def __init__(self, name: str, app: FastAPI) -> None:
        self.name = name
        self.http = httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url=f"http://{name}", timeout=120)
        self.calls: dict[str, int] = {}
        self.log: list[tuple[str, dict[str, Any]]] = []
        self.peak: dict[str, int] = {}
        self._in_flight: dict[str, int] = {}
        self.headers = {"content-type": "application/json"}

    def in_flight(self, path: str) -> int:
        """Requests of `path` sent and not yet answered."""
        return self._in_flight.get(path, 0)

    def grant(self, data_root: Path, job_id: str) -> None:
        """Send the write grant of `job_id` (what the worker's clients send for each job)."""
        self.headers.update(grant_headers(data_root, job_id))

    async def call(self, path: str, body: BaseModel, response: type[T], *, idempotent: bool = True,
                   on_call: CallHook | None = None) -> T:
        self.calls[path] = self.calls.get(path, 0) + 1
        self.log.append((path, body.model_dump(mode="json")))
        self._in_flight[path] = self._in_flight.get(path, 0) + 1
        self.peak[path] = max(self.peak.get(path, 0), self._in_flight[path])
        try:
            r = await self.http.post(path, content=body.model_dump_json(),
                                     headers=self.headers)
        finally:
            self._in_flight[path] -= 1
        if r.status_code >= 400:
            err = r.json().get("error", {}) if r.headers.get("content-type", "").startswith("application/json") else {}
            code, message = err.get("code", "http_error"), err.get("message", r.text)
            raise ToolCallError(self.name, path, r.status_code, code, message)
        out = response.model_validate_json(r.content)
        if on_call is not None:
            on_call(CallRecord(self.name, path, True, r.status_code, 1, 0.0, out))
        return out


@dataclass
class Clients:
    vision: AsgiServiceClient
    geometry: AsgiServiceClient
    vlm: AsgiServiceClient


@dataclass
class FakeContext:
    """`JobContext` of a test job: events in a list, cancellation by flag."""

    job_id: str
    data_root: Path
    clients: Any
    events: list[dict[str, Any]] = field(default_factory=list)
    cancelled: bool = False
    reports: list[JobAccounting] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in ("vision", "geometry", "vlm"):
            client = getattr(self.clients, name, None)
            if isinstance(client, AsgiServiceClient):
                client.grant(self.data_root, self.job_id)

    async def emit(self, type: str, *, stage: str | None = None, message: str | None = None,
                   data: dict[str, Any] | None = None) -> None:
        self.events.append({"type": type, "stage": stage, "message": message, "data": data or {}})

    async def set_stage(self, stage: str, progress: float) -> None:
        self.events.append({"type": "stage", "stage": stage, "progress": progress})

    async def check_cancelled(self) -> None:
        if self.cancelled:
            raise JobCancelled(self.job_id)

    async def report(self, accounting: JobAccounting, timings: dict[str, float]) -> None:
        self.reports.append(accounting)


@contextlib.asynccontextmanager
async def service_apps(root: Path, *, vision: dict[str, Any] | None = None,
                       simvlm: dict[str, Any] | None = None) -> AsyncIterator[dict[str, FastAPI]]:
    """The three service apps over `root`, lifespans running; `vision`/`simvlm` override their settings."""
    from tab_geometry.config import Settings as GeometrySettings
    from tab_geometry.main import create_app as geometry_app
    from tab_sim.vlm.app import create_app as sim_app
    from tab_sim.vlm.config import SimVLMSettings
    from tab_vision.config import Settings as VisionSettings
    from tab_vision.main import create_app as vision_app
    from tab_vlm.backends.openai import OpenAIBackend
    from tab_vlm.config import Settings as VLMSettings
    from tab_vlm.main import create_app as vlm_app

    if vision:
        shutil.rmtree(root / "cache" / "vision", ignore_errors=True)  # its key does not hold the oracle's settings
    sim = sim_app(SimVLMSettings(data_dir=root, **(simvlm or {})))
    apps = {
        "vision": vision_app(VisionSettings(TAB_DATA_DIR=root, backends=["oracle"], warmup=False, max_concurrency=64,
                                            **(vision or {}))),
        "geometry": geometry_app(GeometrySettings(TAB_DATA_DIR=root)),
        "vlm": vlm_app(VLMSettings(TAB_DATA_DIR=root, base_url="http://simvlm/v1", model="simulated-vlm"),
                       backend_factory=lambda s: OpenAIBackend(s, transport=httpx.ASGITransport(app=sim))),
    }
    async with contextlib.AsyncExitStack() as stack:
        for app in apps.values():
            await stack.enter_async_context(app.router.lifespan_context(app))
        try:
            yield apps
        finally:
            if vision:
                shutil.rmtree(root / "cache" / "vision", ignore_errors=True)


@contextlib.asynccontextmanager
async def service_stack(root: Path, *, vision: dict[str, Any] | None = None,
                        simvlm: dict[str, Any] | None = None) -> AsyncIterator[Clients]:
    """Start the three services (lifespans run) over `root`; `vision`/`simvlm` override their settings."""
    async with service_apps(root, vision=vision, simvlm=simvlm) as apps:
        clients = Clients(**{name: AsgiServiceClient(name, app) for name, app in apps.items()})
        try:
            yield clients
        finally:
            for c in (clients.vision, clients.geometry, clients.vlm):
                await c.http.aclose()


def crafted_queries(gt: GroundTruth) -> list[ReferringQuery]:
    """Referring expressions for every non-structural object that a colour (or colour + size) singles out."""
    structural = ("floor", "wall", "ceiling", "door", "window")
    things = [o for o in gt.objects if not o.structural and o.label not in structural]
    out: list[ReferringQuery] = []
    for obj in things:
        same = [o for o in things if o.label == obj.label]
        color, size = obj.attributes.get("color", ""), obj.attributes.get("size", "")
        if len(same) == 1:
            words, attrs = [obj.label], []
        elif sum(o.attributes.get("color") == color for o in same) == 1:
            words, attrs = [color, obj.label], [color]
        elif sum((o.attributes.get("color"), o.attributes.get("size")) == (color, size) for o in same) == 1:
            words, attrs = [size, color, obj.label], [size, color]
        else:
            continue
        out.append(ReferringQuery(
            scene_id=gt.scene_id, object_id=obj.id, object_name=obj.label, ann_id=str(obj.id),
            description=f"the {' '.join(words)} in the room", unique=len(same) == 1,
            easy_or_hard="hard" if len(same) > 2 else "easy", dep_or_indep="indep",
            target_class=" ".join(words), attributes=attrs, scene_feature=f"A room with a {obj.label}."))
    return out


def make_scene(root: Path, scene_id: str, *, seed: int, frames: int, noisy: bool = False) -> list[ReferringQuery]:
    """Register a generated scene (`tests.utils.synthetic`, cached) with its ground truth; its referring queries,
    crafted from the objects when the generator wrote none.

    `noisy` asks for `SensorConfig()`, which is the clean sensor: the ablation test's imperfection comes from its
    simulators, and its recorded means were measured so."""
    from tab_sim.sensor import SensorConfig

    sensor = SensorConfig() if noisy else SensorConfig.clean()
    register_synthetic_scene(root, scene_id, seed=seed, num_frames=frames, sensor=sensor, with_ground_truth=True)
    gt_dir = root / "scenes" / scene_id / "gt"
    queries = [ReferringQuery.model_validate(q) for q in json.loads((gt_dir / "queries.json").read_text())]
    if not queries:
        queries = crafted_queries(GroundTruth.model_validate_json((gt_dir / "objects.json").read_text()))
        (gt_dir / "queries.json").unlink()  # a hard link into the scene cache: replace it, never write through
        (gt_dir / "queries.json").write_text(json.dumps([q.model_dump() for q in queries]))
    return queries


def iou(box: AABB, gt_center: list[float], gt_size: list[float]) -> float:
    """3D IoU of a result box and a ground-truth centre+size (`tab_scenes.boxes`, the project's one)."""
    return float(iou_3d_many([*box.center, *box.size], [[*gt_center, *gt_size]])[0])
