"""One job's run: the context, the meter, the typed state, the trace, and the one way to invoke a tool."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tab_agent.pipeline.context import JobContext, PipelineFailure
from tab_agent.pipeline.meter import Meter
from tab_agent.pipeline.registry import ToolRegistry, ToolUsageError
from tab_agent.pipeline.state import PipelineState
from tab_agent.pipeline.trace import StepRecord, Trace
from tab_common.artifacts import job_ref

log = logging.getLogger(__name__)


@dataclass
class Run:
    ctx: JobContext
    state: PipelineState
    registry: ToolRegistry
    trace: Trace
    meter: Meter
    _current: StepRecord | None = field(default=None, repr=False)

    @property
    def job_dir_ref(self) -> str:
        """Artifact reference of this job's folder (without the trailing slash; files are `f"{ref}/name"`)."""
        return job_ref(self.ctx.job_id).rstrip("/")

    @property
    def job_dir(self) -> Path:
        path = Path(self.ctx.data_root) / self.job_dir_ref
        path.mkdir(parents=True, exist_ok=True)
        return path

    def fallback(self, code: str) -> None:
        """Record a fallback in the result and on the step that took it."""
        self.state.fallbacks.append(code)
        if self._current is not None:
            self._current.fallbacks.append(code)
        log.info("fallback %s", code)

    async def invoke(
        self, name: str, args: dict[str, Any], thought: str, *, raw_reply: str | None = None
    ) -> StepRecord:
        """Validate, run and record one tool call; usage errors and method failures land on the record.

        `PipelineFailure` is recorded and re-raised: the skill planner stops, the ReAct planner shows it to the LLM.
        """
        record = self.trace.new_step(thought, f"{name}({_json(args)})", tool=name, args=args, raw_reply=raw_reply)
        self._current = record
        before_vlm = self.meter.accounting.vlm.model_calls
        before_vision = self.meter.accounting.vision.frames - self.meter.accounting.vision.cache_hits
        start = time.perf_counter()
        try:
            tool = self.registry.get(name)
            parsed = tool.parse_args(args)
            await self.ctx.set_stage(tool.stage, tool.progress)
            with self.meter.stage(tool.stage):
                out = await tool.handler(self, parsed)
            record.observation = out.model_dump(mode="json", exclude_none=True)
        except ToolUsageError as exc:
            record.error = exc.as_dict()
        except PipelineFailure as exc:
            record.error = {"code": exc.code, "message": exc.message}
            raise
        finally:
            record.duration_s = round(time.perf_counter() - start, 4)
            record.vlm_calls = self.meter.accounting.vlm.model_calls - before_vlm
            acc = self.meter.accounting.vision
            record.vision_frames = acc.frames - acc.cache_hits - before_vision
            self._current = None
            await self.meter.report()
            await self.ctx.emit(
                "step", stage=record.tool, message=record.action[:200],
                data={"step": record.step, "tool": record.tool, "ok": record.error is None,
                      "fallbacks": record.fallbacks, "duration_s": record.duration_s},
            )
        return record


def _json(args: dict[str, Any]) -> str:
    return json.dumps(args, separators=(", ", ": "))


__all__ = ["Run"]
