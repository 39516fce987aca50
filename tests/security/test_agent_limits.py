"""The agent API under hostile values, many event streams and a Redis outage: 4xx or 503, never a 500.

Each test reproduces a defect of issue 19: `cursor=nan`, 100,000 threshold steps, a query of spaces, a 2 MB
JSON body, event streams starving request handling, job endpoints answering 500 while Redis is down, a
restart losing the jobs, and the OpenAPI document referencing a schema it does not define.
"""

from __future__ import annotations

import asyncio
import subprocess
from pathlib import Path
from typing import Any

import httpx
import pytest

from tab_agent.main import create_app
from tab_eval.stack import devstack_module
from tab_geometry.config import Settings as GeometrySettings
from tab_geometry.main import create_app as geometry_app
from tab_vision.config import Settings as VisionSettings
from tab_vision.main import create_app as vision_app
from tab_vlm.config import Settings as VLMSettings
from tab_vlm.main import create_app as vlm_app
from tests.agent.helpers import api_client, isolated_settings, register_minimal_scene
from tests.utils.redis_server import RedisProcess

GROUND = {"scene_id": "scene_a", "query": "the chair"}


def _code(response: httpx.Response) -> str:
    return str(response.json()["error"]["code"])


@pytest.mark.parametrize("cursor", ["nan", "inf", "-1", "1e400", "0x10"])
async def test_bad_cursors_are_422(client: httpx.AsyncClient, cursor: str) -> None:
    answer = await client.get("/v1/jobs", params={"cursor": cursor})
    assert (answer.status_code, _code(answer)) == (422, "invalid_cursor")


@pytest.mark.parametrize("body", [
    {**GROUND, "options": {"threshold_steps": [0.5] * 100_000}},
    {**GROUND, "query": "    "},
    {**GROUND, "query": "\t\n"},
    {**GROUND, "options": {"seed": -1}},
])
async def test_hostile_ground_values_are_422(client: httpx.AsyncClient, data_root: Path, body: dict[str, Any]) -> None:
    register_minimal_scene(data_root)
    answer = await client.post("/v1/ground", json=body)
    assert (answer.status_code, _code(answer)) == (422, "validation_error"), answer.text[:300]


async def test_a_large_json_body_is_413_declared_or_chunked(client: httpx.AsyncClient) -> None:
    big = b'{"scene_id": "scene_a", "query": "' + b"x" * (2 << 20) + b'"}'

    async def chunks() -> Any:
        for i in range(0, len(big), 65536):
            yield big[i:i + 65536]

    for content in (big, chunks()):
        answer = await client.post("/v1/ground", content=content, headers={"content-type": "application/json"})
        assert (answer.status_code, _code(answer)) == (413, "payload_too_large")


async def test_event_streams_have_their_own_pool_and_a_bound(redis_server: RedisProcess, data_root: Path) -> None:
    register_minimal_scene(data_root)
    settings = isolated_settings(redis_server.url, data_root, max_sse_streams=2, redis_max_connections=4)
    app = create_app(settings)
    async with api_client(app) as client:
        job_id = (await client.post("/v1/ground", json=GROUND)).json()["job_id"]
        assert app.state.streams.redis.connection_pool is not app.state.store.redis.connection_pool
        app.state.stream_slots.open = 2  # two followers hold the replica's streams
        refused = await client.get(f"/v1/jobs/{job_id}/events")
        assert (refused.status_code, _code(refused)) == (503, "too_many_streams")
        assert int(refused.headers["Retry-After"]) >= 1
        # request handling is untouched by the streams: many concurrent reads on a pool of 4 all succeed
        reads = await asyncio.gather(*(client.get(f"/v1/jobs/{job_id}") for _ in range(40)))
        assert {r.status_code for r in reads} == {200}
        app.state.stream_slots.open = 0
        await client.post(f"/v1/jobs/{job_id}/cancel")
        stream = await client.get(f"/v1/jobs/{job_id}/events")
        assert stream.status_code == 200 and "cancelled" in stream.text
        assert app.state.stream_slots.open == 0, "a finished stream gives its slot back"


async def test_redis_outage_is_503_with_retry_after_and_aof_keeps_jobs(data_root: Path, tmp_path: Path) -> None:
    """The local stack's Redis (devstack's command, AOF on): down -> 503s; restarted -> the job is still there."""
    port = devstack_module().free_port()
    command = devstack_module().redis_command(port, tmp_path / "redis")
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    redis = RedisProcess(port, proc)
    try:
        await _wait_redis(port)
        register_minimal_scene(data_root)
        async with api_client(create_app(isolated_settings(redis.url, data_root))) as client:
            job_id = (await client.post("/v1/ground", json=GROUND)).json()["job_id"]
            await asyncio.sleep(1.2)  # appendfsync everysec
            redis.stop()
            down = [await client.get(f"/v1/jobs/{job_id}"), await client.get("/v1/jobs"),
                    await client.post("/v1/ground", json=GROUND), await client.delete(f"/v1/jobs/{job_id}")]
            assert [(a.status_code, _code(a)) for a in down] == [(503, "unavailable")] * 4, [a.text for a in down]
            assert all(int(a.headers["Retry-After"]) >= 1 for a in down)
            redis = RedisProcess(port, subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            await _wait_redis(port)
            back = await client.get(f"/v1/jobs/{job_id}")
            assert back.status_code == 200 and back.json()["status"] == "queued"
    finally:
        redis.stop()


async def _wait_redis(port: int) -> None:
    for _ in range(100):
        try:
            _, writer = await asyncio.open_connection("127.0.0.1", port)
            writer.close()
            return
        except OSError:
            await asyncio.sleep(0.05)
    raise RuntimeError("redis did not start")


def _refs(node: Any) -> set[str]:
    if isinstance(node, dict):
        return {node["$ref"]} if isinstance(node.get("$ref"), str) else set().union(*map(_refs, node.values()))
    if isinstance(node, list):
        return set().union(*map(_refs, node)) if node else set()
    return set()


async def test_every_openapi_reference_resolves(agent_settings: Any, tool_root: Path) -> None:
    apps = [
        create_app(agent_settings),
        vision_app(VisionSettings(TAB_DATA_DIR=tool_root, backends=["oracle"], warmup=False)),
        geometry_app(GeometrySettings(TAB_DATA_DIR=tool_root)),
        vlm_app(VLMSettings(base_url="http://127.0.0.1:9/v1", model="m")),
    ]
    for app in apps:
        schema = app.openapi()
        defined = {f"#/components/schemas/{name}" for name in schema.get("components", {}).get("schemas", {})}
        assert _refs(schema) <= defined, (app.title, sorted(_refs(schema) - defined))


async def test_artifact_names_with_long_components_are_422(client: httpx.AsyncClient, data_root: Path) -> None:
    register_minimal_scene(data_root)
    job_id = (await client.post("/v1/ground", json=GROUND)).json()["job_id"]
    answer = await client.get(f"/v1/jobs/{job_id}/artifacts/{'a' * 300}.png")
    assert (answer.status_code, _code(answer)) == (422, "invalid_artifact_ref")
