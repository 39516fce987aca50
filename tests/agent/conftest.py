"""Fixtures of the agent tests: isolated settings on the session Redis, the app, a registered scene."""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import httpx
import pytest

from tab_agent.config import Settings
from tab_agent.main import create_app
from tests.agent.helpers import api_client, isolated_settings, register_minimal_scene
from tests.utils.redis_server import RedisProcess


@pytest.fixture
def settings(redis_server: RedisProcess, data_root: Path) -> Settings:
    return isolated_settings(redis_server.url, data_root)


@pytest.fixture
def scene_id(data_root: Path) -> str:
    return register_minimal_scene(data_root).scene_id


@pytest.fixture
async def client(settings: Settings) -> AsyncIterator[httpx.AsyncClient]:
    async with api_client(create_app(settings)) as c:
        yield c
