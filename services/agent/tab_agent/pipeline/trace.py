"""Step records: the TAB-style Thought / Action / Observation trace, kept as data and written as trace.json."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class StepRecord:
    """One planner step: what it thought, the action it took, what came back, and what it cost."""

    step: int
    thought: str
    action: str
    tool: str | None = None
    args: dict[str, Any] = field(default_factory=dict)
    observation: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    fallbacks: list[str] = field(default_factory=list)
    raw_reply: str | None = None
    duration_s: float = 0.0
    vlm_calls: int = 0
    vision_frames: int = 0

    def observation_text(self) -> str:
        """What the ReAct planner reads back: the observation or the error, as JSON (never a Python repr)."""
        if self.error is not None:
            body: dict[str, Any] = {"ok": False, "error": self.error}
        else:
            body = {"ok": True, **(self.observation or {})}
        if self.fallbacks:
            body["fallbacks"] = self.fallbacks
        return json.dumps(body, separators=(",", ":"))


@dataclass
class Trace:
    """All steps of one job, in order."""

    job_id: str
    planner: str
    query: str
    steps: list[StepRecord] = field(default_factory=list)

    def new_step(self, thought: str, action: str, **kw: Any) -> StepRecord:
        record = StepRecord(step=len(self.steps) + 1, thought=thought, action=action, **kw)
        self.steps.append(record)
        return record

    @property
    def tools_run(self) -> list[str]:
        """Tools that ran successfully, in order (what the ablation tests read)."""
        return [s.tool for s in self.steps if s.tool is not None and s.error is None]

    def to_json(self, **extra: Any) -> str:
        return json.dumps(
            {"job_id": self.job_id, "planner": self.planner, "query": self.query, **extra,
             "steps": [asdict(s) for s in self.steps]},
            indent=1,
        )


__all__ = ["StepRecord", "Trace"]
