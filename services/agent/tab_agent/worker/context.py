"""`JobContext` (pipeline/context.py) of one running job: events, stage, cancellation, the live accounting."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tab_agent.clients.tools import BoundToolClients, ToolClientPool
from tab_agent.errors import JobCancelled
from tab_agent.jobs.store import JobStore
from tab_schemas.agent import JobAccounting


class WorkerJobContext:
    """Built by the worker per job; the pipeline sees it only through the `JobContext` protocol.

    The worker keeps no accounting of its own: `accounting` and `timings` are what the pipeline's `Meter` last
    reported (persisted at once, so the job's live view shows them), and the worker adds only `queue_wait` and
    `total` to the timings when the job ends.
    """

    def __init__(self, job_id: str, data_root: Path, store: JobStore, pool: ToolClientPool) -> None:
        self.job_id = job_id
        self.data_root = data_root
        self.store = store
        self.accounting = JobAccounting()
        self.timings: dict[str, float] = {}
        self.clients: BoundToolClients = pool.bind(job_id)
        self._progress = 0.0

    async def emit(
        self, type: str, *, stage: str | None = None, message: str | None = None, data: dict[str, Any] | None = None
    ) -> None:
        await self.store.emit(self.job_id, type, stage=stage, message=message, data=data)

    async def set_stage(self, stage: str, progress: float) -> None:
        """Enter `stage`: a `stage` event, then a `progress` event; progress never goes back within an attempt
        (a stage run again later, e.g. the final reconstruction after MGE, keeps the high-water mark)."""
        self._progress = max(self._progress, min(1.0, max(0.0, progress)))
        await self.store.update(self.job_id, stage=stage, progress=self._progress)
        await self.store.emit(self.job_id, "stage", stage=stage, data={"progress": self._progress})
        await self.store.emit(self.job_id, "progress", stage=stage, data={"progress": self._progress})

    async def check_cancelled(self) -> None:
        if await self.store.cancel_requested(self.job_id):
            raise JobCancelled(f"job {self.job_id} was cancelled")

    async def report(self, accounting: JobAccounting, timings: dict[str, float]) -> None:
        self.accounting = accounting
        self.timings = dict(timings)
        await self.store.update(self.job_id, accounting=accounting, timings=self.timings)


__all__ = ["WorkerJobContext"]
