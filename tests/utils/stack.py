"""A session-wide running stack (every process via scripts/devstack.py) with one finished demo job, shared by the
client, CLI and viewer tests so the stack starts and the pipeline runs once; `secure_demo_stack` is the same
in secure mode (service token and API keys from files), for the viewer's key handling."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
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
    """The running stack, its data root, the demo scene and the first job, followed live over a dropping link.

    `api_key` is set on a secure-mode stack (the key of tenant `default`; None in open mode)."""

    url: str
    data_dir: Path
    scene_id: str
    query: str
    job_id: str = ""
    live_events: list[dict[str, object]] = field(default_factory=list)
    resumed_from: list[str | None] = field(default_factory=list)
    api_key: str | None = None


def secure_env(secrets_dir: Path) -> tuple[dict[str, str], str]:
    """Secrets made by `make secrets` (deploy/credentials.py), mounted as Compose and Kubernetes do: the
    environment pointing every service at the files, and the API key of tenant `default`."""
    proc = subprocess.run([sys.executable, str(REPO / "deploy" / "credentials.py"), "--dir", str(secrets_dir),
                           "init"], capture_output=True, text=True, check=True, timeout=60)
    env = {"TAB_SERVICE_TOKEN_FILE": str(secrets_dir / "service_token"),
           "TAB_AGENT_API_KEYS_FILE": str(secrets_dir / "api_keys.json")}
    return env, proc.stdout.strip()


@contextmanager
def running_demo(root: Path, *, secure: bool) -> Iterator[DemoStack]:
    """Start the stack, register the synthetic scene by uploading its folder, ground one query and follow it."""
    devstack = devstack_module()
    from tab_client import Client

    names = ("redis", "simvlm", "vision", "geometry", "vlm", "agent")
    # the caller's PYTHONPATH too, so a worktree's stack runs the worktree's code (devstack sets only the repo)
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    env, api_key = secure_env(root / "secrets") if secure else ({}, None)
    stack = devstack.DevStack(root, root / "data", {n: devstack.free_port() for n in names},
                              extra_env={"PYTHONPATH": path, **env})
    stack.start(timeout_s=120)
    try:
        folder = cached_scene_folder("e2e0000_00", seed=7, num_frames=40)
        local = root / "upload" / SCENE_ID
        _copy_tree(folder, local)
        query = json.loads((local / "gt" / "queries.json").read_text())[0]["description"]
        demo = DemoStack(url=stack.urls["agent"], data_dir=stack.data_dir, scene_id=SCENE_ID, query=query,
                         api_key=api_key)
        transport = DroppingTransport(drops=3, limit=1500)
        with Client(demo.url, transport=transport, reconnect_delay_s=0.05, api_key=api_key or "") as client:
            client.register_scene(local)
            job = client.ground(SCENE_ID, query, object_id="3", ann_id="0")
            demo.job_id = job.job_id
            demo.live_events = [e.model_dump(mode="json") for e in job.events()]
        demo.resumed_from = transport.event_requests
        yield demo
    finally:
        stack.stop()


@pytest.fixture(scope="session")
def demo_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoStack]:
    """The stack in open mode (no keys, no service token), as `make up` runs it."""
    with running_demo(tmp_path_factory.mktemp("demo-stack"), secure=False) as demo:
        yield demo


@pytest.fixture(scope="session")
def secure_demo_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoStack]:
    """The stack in secure mode, as Compose and Kubernetes run it: the service token and the API keys file from
    `make secrets`, read through the `_FILE` variables."""
    with running_demo(tmp_path_factory.mktemp("secure-demo-stack"), secure=True) as demo:
        yield demo
