"""The Meter's critical path: sequential model requests add, a concurrent round costs its longest request."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from tab_agent.pipeline.endpoints import VISION_MARKS, VLM_SCORE
from tab_agent.pipeline.meter import Meter
from tab_schemas.common import ModelAccounting
from tests.agent.pipeline.stack import FakeContext


class Answer(BaseModel):
    accounting: ModelAccounting


class Timed:
    """A service client answering after `latency_ms` of (reported) model time; marks run no model."""

    name = "vlm"

    async def call(self, path: str, body: BaseModel, response: type[Answer], **_: Any) -> Answer:
        ms = float(getattr(body, "ms", 0))
        await asyncio.sleep(ms / 1000)
        calls = 0 if path == VISION_MARKS else 1
        return Answer(accounting=ModelAccounting(model_calls=calls, latency_ms=ms if calls else 0.0))


class Body(BaseModel):
    ms: float


class Clients:
    vlm = Timed()
    vision = Timed()
    geometry = Timed()


async def test_sequential_requests_add_and_a_round_counts_its_longest(tmp_path: Path) -> None:
    ctx = FakeContext(job_id="m", data_root=tmp_path, clients=Clients())
    meter = Meter(ctx)
    await meter.call("vlm", VLM_SCORE, Body(ms=50), Answer)
    await meter.call("vlm", VLM_SCORE, Body(ms=30), Answer)
    with meter.round():
        await asyncio.gather(*(meter.call("vlm", VLM_SCORE, Body(ms=ms), Answer) for ms in (20, 60, 40)))
    await meter.call("vision", VISION_MARKS, Body(ms=10), Answer)  # no model: not on the critical path
    acc = meter.accounting
    assert acc.critical_path_rounds == 3 and abs(acc.critical_path_s - 0.14) < 1e-6
    assert abs(acc.model_busy_s - 0.2) < 1e-6
    assert acc.by_kind == {"vlm.score": 5, "vision.marks": 1}
    assert acc.requests_by_kind == {"vlm.score": 5, "vision.marks": 1}
    await meter.report()
    assert ctx.reports[-1] == acc and ctx.reports[-1] is not acc
