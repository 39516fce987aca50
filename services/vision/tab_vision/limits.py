"""Per-replica concurrency limit: a full replica answers 429 `busy` at once, so the agent's client can try
another replica instead of queueing behind a GPU it cannot see."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from prometheus_client import Counter, Gauge

from tab_common.errors import Busy

IN_FLIGHT = Gauge("tab_vision_in_flight", "Requests being served by this replica")
REJECTED = Counter("tab_vision_busy_total", "Requests refused with 429 because the replica was full")


class ConcurrencyLimit:
    """Counts requests in flight on one event loop (no lock needed: no await between check and increment)."""

    def __init__(self, limit: int, retry_after_s: float) -> None:
        self.limit = limit
        self.retry_after_s = retry_after_s
        self.in_flight = 0

    @asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        if self.in_flight >= self.limit:
            REJECTED.inc()
            raise Busy(f"replica at capacity ({self.limit} requests in flight)", retry_after_s=self.retry_after_s,
                       details={"limit": self.limit})
        self.in_flight += 1
        IN_FLIGHT.inc()
        try:
            yield
        finally:
            self.in_flight -= 1
            IN_FLIGHT.dec()


__all__ = ["ConcurrencyLimit"]
