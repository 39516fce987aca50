"""A session-wide running stack (every process via scripts/devstack.py) with one finished demo job, shared by the
client, CLI and viewer tests so the stack starts and the pipeline runs once."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from tab_eval.stack import devstack_module
from tests.utils.synthetic import _copy_tree, cached_scene_folder

REPO = Path(__file__).resolve().parents[2]
SCENE_ID = "e2e0000_00"  # the simulated VLM finds its ground truth by the generated id


class DroppingStream(httpx.SyncByteStream):
    """An SSE body that breaks (`httpx.ReadError`) after `limit` bytes, mid-event: a dropped connection."""

    def __init__(self, inner: httpx.SyncByteStream, limit: int) -> None:
        self.inner = inner
        self.limit = limit

    def __iter__(self) -> Iterator[bytes]:
        sent = 0
        for chunk in self.inner:
            if sent + len(chunk) > self.limit:
                yield chunk[: self.limit - sent]
                raise httpx.ReadError("connection dropped by the test")
            sent += len(chunk)
            yield chunk

    def close(self) -> None:
        self.inner.close()


class DroppingTransport(httpx.HTTPTransport):
    """Cuts the first `drops` event streams after `limit` bytes each; everything else passes untouched."""

    def __init__(self, *, drops: int, limit: int) -> None:
        super().__init__()
        self.drops = drops
        self.limit = limit
        self.event_requests: list[str | None] = []

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = super().handle_request(request)
        if request.url.path.endswith("/events"):
            self.event_requests.append(request.headers.get("Last-Event-ID"))
            if self.drops > 0:
                self.drops -= 1
                assert isinstance(response.stream, httpx.SyncByteStream)
                response.stream = DroppingStream(response.stream, self.limit)
        return response


@dataclass
class DemoStack:
    """The running stack, its data root, the demo scene and the first job, followed live over a dropping link."""

    url: str
    data_dir: Path
    scene_id: str
    query: str
    job_id: str = ""
    live_events: list[dict[str, object]] = field(default_factory=list)
    resumed_from: list[str | None] = field(default_factory=list)


@pytest.fixture(scope="session")
def demo_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoStack]:
    """Start the stack, register the synthetic scene by uploading its folder, ground one query and follow it."""
    devstack = devstack_module()
    from tab_client import Client

    root = tmp_path_factory.mktemp("demo-stack")
    names = ("redis", "simvlm", "vision", "geometry", "vlm", "agent")
    # the caller's PYTHONPATH too, so a worktree's stack runs the worktree's code (devstack sets only the repo)
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    stack = devstack.DevStack(root, root / "data", {n: devstack.free_port() for n in names},
                              extra_env={"PYTHONPATH": path})
    stack.start(timeout_s=120)
    try:
        folder = cached_scene_folder("e2e0000_00", seed=7, num_frames=40)
        local = root / "upload" / SCENE_ID
        _copy_tree(folder, local)
        query = json.loads((local / "gt" / "queries.json").read_text())[0]["description"]
        demo = DemoStack(url=stack.urls["agent"], data_dir=stack.data_dir, scene_id=SCENE_ID, query=query)
        transport = DroppingTransport(drops=3, limit=1500)
        with Client(demo.url, transport=transport, reconnect_delay_s=0.05) as client:
            client.register_scene(local)
            job = client.ground(SCENE_ID, query, object_id="3", ann_id="0")
            demo.job_id = job.job_id
            demo.live_events = [e.model_dump(mode="json") for e in job.events()]
        demo.resumed_from = transport.event_requests
        yield demo
    finally:
        stack.stop()
