"""The Python client against a running stack: register (upload), ground, follow to the end across dropped
connections, download the exports, cancel, delete; sync and async."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from plyfile import PlyData

from tab_client import ApiError, AsyncClient, Client
from tab_schemas.agent import JobStatus
from tests.utils.stack import DemoStack

pytestmark = pytest.mark.e2e


def test_followed_job_succeeds_and_the_dropped_stream_lost_and_repeated_nothing(demo_stack: DemoStack) -> None:
    with Client(demo_stack.url) as client:
        job = client.job(demo_stack.job_id)
        assert job.state.status == JobStatus.succeeded, job.state.error
        clean = [e.model_dump(mode="json") for e in job.events()]
    assert demo_stack.live_events == clean
    ids = [e["id"] for e in clean]
    assert len(ids) == len(set(ids)) and ids == sorted(ids, key=lambda i: tuple(map(int, i.split("-"))))
    # three connections were cut mid-stream; each reconnect resumed after the last event it had received
    assert len(demo_stack.resumed_from) >= 4 and demo_stack.resumed_from[0] is None
    assert all(r in ids for r in demo_stack.resumed_from[1:4])
    progress = [float(e["data"]["progress"]) for e in clean if e["type"] == "progress"]
    assert len(progress) >= 8 and progress == sorted(progress)
    kinds = {e["type"] for e in clean}
    assert {"status", "stage", "progress", "step", "result"} <= kinds


def test_downloads_exports_and_artifacts(demo_stack: DemoStack, tmp_path: Path) -> None:
    with Client(demo_stack.url) as client:
        job = client.job(demo_stack.job_id)
        result = job.state.result
        assert result is not None
        target = PlyData.read(str(job.download("target.ply", tmp_path)))
        box = PlyData.read(str(job.download("box.ply", tmp_path / "box_mesh.ply")))
        pred = json.loads(job.download("scanrefer.json", tmp_path).read_text())
        picture = job.download("box_views", tmp_path)
        names = {a.name for a in job.artifacts()}
    vertex = target["vertex"]
    assert len(vertex) == result.num_points
    rgb = np.stack([vertex[c] for c in ("red", "green", "blue")], axis=1)
    assert (rgb != 128).any(axis=1).mean() > 0.5, "most target points take a colour from the frames that built them"
    corners = np.stack([box["vertex"][a] for a in "xyz"], axis=1)
    assert len(box["face"]) == 12
    assert np.allclose(corners.min(0), np.asarray(result.aabb.center) - np.asarray(result.aabb.size) / 2, atol=1e-4)
    assert pred[0]["scene_id"] == demo_stack.scene_id and (pred[0]["object_id"], pred[0]["ann_id"]) == ("3", "0")
    assert picture.name == "box_views.png" and picture.read_bytes()[:4] == b"\x89PNG"
    assert {"trace.json", "result.json", "target.ply", "box_views.png"} <= names
    with Client(demo_stack.url) as client, pytest.raises(ApiError) as missing:
        client.job(demo_stack.job_id).download("nope.bin", tmp_path)
    assert missing.value.status == 404 and missing.value.code == "artifact_not_found"


def test_async_client_cancels_and_deletes(demo_stack: DemoStack) -> None:
    async def run() -> tuple[JobStatus, int]:
        async with AsyncClient(demo_stack.url) as client:
            job = await client.ground(demo_stack.scene_id, demo_stack.query, {"mge": False})
            await job.cancel()
            final = await job.wait()
            await job.delete()
            try:
                await client.job(job.job_id)
            except ApiError as exc:
                return final.status, exc.status
            return final.status, 200

    status, after_delete = asyncio.run(run())
    assert (status, after_delete) == (JobStatus.cancelled, 404)


def test_bad_input_is_refused_before_or_by_the_server(demo_stack: DemoStack) -> None:
    with Client(demo_stack.url) as client:
        with pytest.raises(ValueError, match="stee"):
            client.ground(demo_stack.scene_id, "the chair", {"stee": True})
        with pytest.raises(ApiError) as unknown:
            client.ground("no_such_scene", "the chair")
        assert (unknown.value.status, unknown.value.code) == (404, "scene_not_found")
        scenes = {s.scene_id for s in client.scenes()}
    assert demo_stack.scene_id in scenes


class LosingTransport(httpx.HTTPTransport):
    """Delivers the first POST /v1/ground to the server, then loses its answer (a timeout after the commit)."""

    def __init__(self) -> None:
        super().__init__()
        self.keys: list[str | None] = []

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = super().handle_request(request)
        if request.method == "POST" and request.url.path == "/v1/ground":
            self.keys.append(request.headers.get("Idempotency-Key"))
            if len(self.keys) == 1:
                response.close()
                raise httpx.ReadError("answer lost by the test")
        return response


def test_a_retried_submission_makes_one_job(demo_stack: DemoStack) -> None:
    transport = LosingTransport()
    query = "the retried query about a chair"
    with Client(demo_stack.url, transport=transport) as client:
        job = client.ground(demo_stack.scene_id, query, {"mge": False, "ste": False})
        job.cancel()
        same = [j for j in client.jobs(limit=100).data if j.query == query]
    assert len(transport.keys) == 2 and transport.keys[0] == transport.keys[1] and transport.keys[0]
    assert [j.job_id for j in same] == [job.job_id]


class AsyncDroppingTransport(httpx.AsyncHTTPTransport):
    """The async twin of `tests.utils.stack.DroppingTransport`: cuts the first `drops` event streams."""

    def __init__(self, *, drops: int, limit: int) -> None:
        super().__init__()
        self.drops = drops
        self.limit = limit
        self.resumed_from: list[str | None] = []

    async def handle_async_request(self, request: httpx.Request) -> httpx.Response:
        response = await super().handle_async_request(request)
        if request.url.path.endswith("/events"):
            self.resumed_from.append(request.headers.get("Last-Event-ID"))
            if self.drops > 0:
                self.drops -= 1
                inner, limit = response.stream, self.limit

                async def cut() -> AsyncIterator[bytes]:
                    sent = 0
                    async for chunk in inner:
                        if sent + len(chunk) > limit:
                            yield chunk[: limit - sent]
                            raise httpx.ReadError("connection dropped by the test")
                        sent += len(chunk)
                        yield chunk

                response.stream = _Body(cut(), inner)
        return response


class _Body(httpx.AsyncByteStream):
    def __init__(self, body: AsyncIterator[bytes], inner: object) -> None:
        self.body = body
        self.inner = inner

    async def __aiter__(self) -> AsyncIterator[bytes]:
        async for chunk in self.body:
            yield chunk

    async def aclose(self) -> None:
        await self.inner.aclose()


def test_async_events_resume_after_drops_like_the_sync_client(demo_stack: DemoStack) -> None:
    async def replay() -> tuple[list[dict[str, object]], list[str | None]]:
        transport = AsyncDroppingTransport(drops=2, limit=2500)
        async with AsyncClient(demo_stack.url, transport=transport, reconnect_delay_s=0.05) as client:
            job = await client.job(demo_stack.job_id)
            return [e.model_dump(mode="json") async for e in job.events()], transport.resumed_from

    events, resumed = asyncio.run(replay())
    assert events == demo_stack.live_events
    assert len(resumed) == 3 and resumed[0] is None and all(r is not None for r in resumed[1:])
