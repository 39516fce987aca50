"""Fixtures of the security tests: the tool services in process over small scenes, and token settings."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from tab_agent.config import Settings as AgentSettings
from tab_agent.main import create_app as agent_app
from tab_geometry.config import Settings as GeometrySettings
from tab_geometry.main import create_app as geometry_app
from tab_sim.mini_scene import MINI_ID, build_mini_scene
from tab_vision.config import Settings as VisionSettings
from tab_vision.main import create_app as vision_app
from tests.agent.helpers import api_client, isolated_settings
from tests.geometry.scenes import write_scene
from tests.utils.redis_server import RedisProcess

TOKEN = "test-service-token"


@pytest.fixture
def tool_root(tmp_path: Path) -> Path:
    """One data root holding the vision mini scene and geometry's analytic scene."""
    root = tmp_path / "data"
    build_mini_scene(root)
    write_scene(root)
    return root


@pytest.fixture
def vision(tool_root: Path) -> Iterator[TestClient]:
    app = vision_app(VisionSettings(TAB_DATA_DIR=tool_root, backends=["oracle"], warmup=False))
    with TestClient(app) as client:
        yield client


@pytest.fixture
def geometry(tool_root: Path) -> Iterator[TestClient]:
    with TestClient(geometry_app(GeometrySettings(TAB_DATA_DIR=tool_root))) as client:
        yield client


@pytest.fixture
def agent_settings(redis_server: RedisProcess, data_root: Path) -> AgentSettings:
    """The agent in open mode on the session Redis (private key prefix) and a fresh data root."""
    return isolated_settings(redis_server.url, data_root)


@pytest.fixture
async def client(agent_settings: AgentSettings) -> AsyncIterator[httpx.AsyncClient]:
    async with api_client(agent_app(agent_settings)) as c:
        yield c


@pytest.fixture
async def small_upload_client(agent_settings: AgentSettings) -> AsyncIterator[httpx.AsyncClient]:
    async with api_client(agent_app(agent_settings.model_copy(update={"max_upload_mb": 1}))) as c:
        yield c


__all__ = ["MINI_ID", "TOKEN"]
