"""In secure mode the viewer's pages and scripts load without a key (a browser must load them before it can ask
for one) while every /v1 route still answers 401: walked over the app's OpenAPI document, so a route added
later is covered too. The pages and scripts are files shipped with the package: they hold no tenant's data."""

from __future__ import annotations

import re
from pathlib import Path

import httpx
import pytest

from tab_agent.config import Settings
from tab_agent.main import create_app
from tab_common.auth import hash_key

KEY = "tab_the_viewer_test_key"


@pytest.fixture
def secure_app(tmp_path: Path) -> object:
    # No lifespan runs (no Redis): a refused call must be refused before a handler touches any state.
    return create_app(Settings(TAB_DATA_DIR=tmp_path, api_keys=f"acme:{hash_key(KEY)}"))


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}:]+(:path)?\}", "x", path)


async def test_viewer_loads_without_a_key_and_every_v1_route_refuses_one(secure_app: object) -> None:
    paths: dict[str, dict[str, object]] = secure_app.openapi()["paths"]  # type: ignore[attr-defined]
    transport = httpx.ASGITransport(app=secure_app)  # type: ignore[arg-type]
    async with httpx.AsyncClient(transport=transport, base_url="http://agent") as client:
        for path in ("/viewer/", "/viewer/jobs/abc", "/viewer/static/job.js", "/viewer/static/api.js",
                     "/viewer/static/vendor/fetch-event-source/fetch.js"):
            answer = await client.get(path)
            assert answer.status_code == 200, (path, answer.text)
        assert (await client.get("/viewer/static/nope.js")).status_code == 404
        v1 = [(method.upper(), path) for path, ops in paths.items() if path.startswith("/v1/") for method in ops]
        assert len(v1) >= 10
        for method, path in v1:
            answer = await client.request(method, _concrete(path), json={})
            assert answer.status_code == 401, (method, path, answer.text)
            assert answer.json()["error"]["code"] == "unauthorized"
        assert set(paths) - {p for _, p in v1} == {"/healthz", "/readyz", "/metrics"}
