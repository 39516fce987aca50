"""Test helpers of the agent: settings on the session Redis, a minimal registered scene, pipelines to inject."""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import httpx
from fastapi import FastAPI

from tab_agent.config import Settings
from tab_agent.pipeline.context import JobContext, PipelineFailure, ToolCallError
from tab_agent.pipeline.meter import Meter
from tab_agent.worker.app import build_worker
from tab_agent.worker.runner import Pipeline
from tab_scenes.store import save_scene
from tab_schemas.agent import GroundRequest, GroundResult, JobPublic
from tab_schemas.geometry import AABB
from tab_schemas.scene import FrameRecord, Intrinsics, SceneModel

IDENTITY = [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]


def isolated_settings(redis_url: str, data_root: Path, **overrides: Any) -> Settings:
    """Settings on the shared test Redis with a private key prefix and queue, fast heartbeats and sweeps."""
    tag = uuid.uuid4().hex[:10]
    values: dict[str, Any] = {
        "redis_url": redis_url, "key_prefix": f"t{tag}", "queue_name": f"q{tag}", "TAB_DATA_DIR": data_root,
        "heartbeat_s": 1, "sweep_interval_s": 1, "retry_delay_s": 0.0,
        "sse_keepalive_s": 0.5, "shutdown_grace_s": 0, "replica_backoff_s": 0.5, "tool_attempts": 3,
        "vision_urls": ["http://127.0.0.1:9"], "geometry_urls": ["http://127.0.0.1:9"],
        "vlm_urls": ["http://127.0.0.1:9"],
    }
    values.update(overrides)
    return Settings.model_validate(values)


def register_minimal_scene(data_root: Path, scene_id: str = "scene_a") -> SceneModel:
    """A registry record with two frames; enough for API tests that never read pixels."""
    color = Intrinsics(fx=1000, fy=1000, cx=648, cy=484, width=1296, height=968)
    depth = Intrinsics(fx=500, fy=500, cx=320, cy=240, width=640, height=480)
    frames = [
        FrameRecord(index=i, name=f"{i:05d}", color=f"scenes/{scene_id}/{i:05d}.jpg",
                    depth=f"scenes/{scene_id}/{i:05d}.png", pose_c2w=IDENTITY, valid=i == 0,
                    invalid_reason=None if i == 0 else "empty depth")
        for i in range(2)
    ]
    scene = SceneModel(
        scene_id=scene_id, layout="tab", source=f"scenes/{scene_id}", depth_scale=1000, color_intrinsics=color,
        depth_intrinsics=depth, axis_alignment=IDENTITY, frames=frames,
    )
    save_scene(data_root, scene)
    return scene


def a_result(confidence: float = 0.9) -> GroundResult:
    return GroundResult(
        aabb=AABB(center=[1.0, 2.0, 0.5], size=[0.4, 0.4, 0.8], corners=[[1.0, 2.0, 0.5]] * 8), obb=None,
        confidence=confidence, num_points=120,
        parsed_query=None, reference_frame=0, mark_id=1, ste_frames=[0], mge_frames=[], threshold_used=0.5,
    )


async def ok_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    meter = Meter(ctx)
    with meter.stage("think"):
        await ctx.set_stage("think", 0.3)
        await ctx.emit("step", stage="think", message="parsed", data={"query": request.query})
    with meter.stage("build"):
        await ctx.set_stage("build", 0.8)
    await meter.report()
    (ctx.data_root / "jobs" / ctx.job_id).mkdir(parents=True, exist_ok=True)
    (ctx.data_root / "jobs" / ctx.job_id / "trace.md").write_text("# trace\n")
    return a_result()


async def failing_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    raise PipelineFailure("no_candidate_frames", "no frame shows a chair", {"threshold": 0.2})


async def crashing_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    raise RuntimeError("bug in a step")


async def outage_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    raise ToolCallError("vision", "/v1/segment", 503, "unavailable", "model loading")


async def cancellable_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    """Loops until cancelled; checks the flag between rounds, as the real pipeline does."""
    await ctx.set_stage("think", 0.1)
    for _ in range(400):
        await ctx.check_cancelled()
        await asyncio.sleep(0.02)
    return a_result()


async def slow_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    """Long enough to be killed mid-job (the crash test sets its length through the query)."""
    seconds = float(request.query.split()[-1])
    await ctx.set_stage("think", 0.2)
    await asyncio.sleep(seconds)
    await ctx.set_stage("build", 0.9)
    return a_result()


@asynccontextmanager
async def api_client(app: FastAPI) -> AsyncIterator[httpx.AsyncClient]:
    """An httpx client on the app in-process, with its lifespan running."""
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://agent") as client:
            yield client


@asynccontextmanager
async def running_worker(settings: Settings, pipeline: Pipeline,
                         transport: httpx.AsyncBaseTransport | None = None) -> AsyncIterator[None]:
    """A real saq worker in this event loop (the crash test uses a subprocess instead)."""
    worker, queue = build_worker(settings, pipeline, transport=transport)
    await queue.connect()
    task = asyncio.create_task(worker.start())
    try:
        yield
    finally:
        await worker.stop()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await queue.disconnect()


async def wait_terminal(client: httpx.AsyncClient, job_id: str, timeout_s: float = 20.0) -> JobPublic:
    async with asyncio.timeout(timeout_s):
        while True:
            job = JobPublic.model_validate((await client.get(f"/v1/jobs/{job_id}")).json())
            if job.status.value in ("succeeded", "failed", "cancelled"):
                return job
            await asyncio.sleep(0.05)
