"""Fixtures: the vlm-proxy wired to the simulated VLM, in process (real httpx client over ASGI) or over a socket."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest
import uvicorn
from fastapi import FastAPI

from tab_sim.vlm.app import create_app as create_sim_app
from tab_sim.vlm.config import SimVLMSettings
from tab_sim.vlm.knowledge import SimKnowledge
from tab_vlm.backends.openai import OpenAIBackend
from tab_vlm.config import Settings
from tab_vlm.main import create_app as create_proxy_app


def write_frames(root: Path, count: int, size_hw: tuple[int, int], name: str = "f{:02d}.jpg") -> Path:
    """`count` distinct random JPEG frames of `size_hw` under `root`, named by `name.format(i)`."""
    rng = np.random.default_rng(0)
    for i in range(count):
        cv2.imwrite(str(root / name.format(i)), rng.integers(0, 255, (*size_hw, 3), dtype=np.uint8))
    return root


@pytest.fixture(scope="session")
def frames_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data root with 64 small distinct JPEG frames (no registered scene): for transport-level behaviour."""
    return write_frames(tmp_path_factory.mktemp("frames"), 64, (96, 128))


_KNOWLEDGE: dict[Path, SimKnowledge] = {}
"""One simulated VLM knowledge per data root for the session: frame thumbnails are computed once."""


@asynccontextmanager
async def proxy_with_sim(
    data_root: Path, *, sim: SimVLMSettings | None = None, sim_app: FastAPI | None = None, **proxy: Any
) -> AsyncIterator[tuple[httpx.AsyncClient, FastAPI]]:
    """The proxy app (lifespan run) whose real OpenAI backend talks to an in-process simulated VLM over ASGI
    (its `perfect` profile unless `sim` says otherwise: these tests isolate the proxy)."""
    settings_sim = sim or SimVLMSettings(profile="perfect", data_dir=data_root)
    knowledge = _KNOWLEDGE.setdefault(data_root, SimKnowledge(data_root))
    sim_app = sim_app or create_sim_app(settings_sim, knowledge)
    settings = Settings(TAB_DATA_DIR=data_root, base_url="http://sim/v1", model="simulated-vlm", **proxy)
    app = create_proxy_app(settings, backend_factory=lambda s: OpenAIBackend(s, transport=httpx.ASGITransport(sim_app)))
    async with (
        app.router.lifespan_context(app),
        httpx.AsyncClient(transport=httpx.ASGITransport(app), base_url="http://proxy") as client,
    ):
        yield client, sim_app


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LiveServer:
    """A uvicorn server in a background thread on a free loopback port; stopped by flag, not by signal."""

    def __init__(self, app: FastAPI) -> None:
        self.port = _free_port()
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning",
                                                    lifespan="off"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def __enter__(self) -> LiveServer:
        self.thread.start()
        deadline = time.monotonic() + 10
        while not self.server.started:
            if time.monotonic() > deadline:
                raise RuntimeError("simulated VLM did not start")
            time.sleep(0.01)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


@pytest.fixture
def live_sim() -> Iterator[Any]:
    """Factory: start a simulated VLM with the given settings on a real socket (stopped after the test)."""
    servers: list[LiveServer] = []

    def start(settings: SimVLMSettings) -> LiveServer:
        server = LiveServer(create_sim_app(settings)).__enter__()
        servers.append(server)
        return server

    yield start
    for server in servers:
        server.__exit__()


@asynccontextmanager
async def proxy_over_socket(data_root: Path, url: str, **proxy: Any) -> AsyncIterator[httpx.AsyncClient]:
    """The proxy (in process) with its default OpenAI backend pointed at a real URL."""
    settings = Settings(TAB_DATA_DIR=data_root, base_url=url, model="simulated-vlm", **proxy)
    app = create_proxy_app(settings)
    async with (
        app.router.lifespan_context(app),
        httpx.AsyncClient(transport=httpx.ASGITransport(app), base_url="http://proxy") as client,
    ):
        yield client




@pytest.fixture(scope="session")
def scene_root(request: pytest.FixtureRequest) -> Path:
    """A data root with registered synthetic scenes and their ground truth (`tests.utils.synthetic_root`)."""
    return Path(request.getfixturevalue("synthetic_root"))
