"""Choosing a replica of a tool service: least requests in flight, round-robin on ties, failing ones backed off."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass


@dataclass
class Replica:
    """One base URL and what the client knows about it right now."""

    url: str
    in_flight: int = 0
    failures: int = 0
    backoff_until: float = 0.0

    def available(self, now: float) -> bool:
        return self.backoff_until <= now


class ReplicaSet:
    """The replicas of one service; not thread-safe, meant for one event loop."""

    def __init__(self, urls: list[str], *, backoff_s: float, backoff_max_s: float) -> None:
        if not urls:
            raise ValueError("a replica set needs at least one URL")
        self.replicas = [Replica(url.rstrip("/")) for url in urls]
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self._turn = itertools.count()

    def acquire(self, exclude: Replica | None = None) -> tuple[Replica, float]:
        """The replica to call next and how long to wait first (> 0 only when every replica is backed off).

        `exclude` (the replica that just failed) is avoided whenever another one is available.
        """
        now = time.monotonic()
        turn = next(self._turn)
        n = len(self.replicas)
        ordered = [self.replicas[(turn + i) % n] for i in range(n)]
        candidates = [r for r in ordered if r.available(now) and r is not exclude] or [
            r for r in ordered if r.available(now)
        ]
        if candidates:
            chosen, wait = min(candidates, key=lambda r: r.in_flight), 0.0
        else:
            chosen = min(ordered, key=lambda r: r.backoff_until)
            wait = chosen.backoff_until - now
        chosen.in_flight += 1
        return chosen, wait

    def release(self, replica: Replica) -> None:
        replica.in_flight = max(0, replica.in_flight - 1)

    def mark_ok(self, replica: Replica) -> None:
        replica.failures = 0
        replica.backoff_until = 0.0

    def mark_failed(self, replica: Replica) -> None:
        """Skip a replica that failed (connect error, 5xx), doubling the pause per consecutive failure."""
        replica.failures += 1
        pause = min(self.backoff_max_s, self.backoff_s * 2 ** (replica.failures - 1))
        replica.backoff_until = time.monotonic() + pause

    def mark_busy(self, replica: Replica, retry_after_s: float | None) -> None:
        """Skip a replica that answered 429 for as long as its Retry-After asks."""
        pause = self.backoff_s if retry_after_s is None else retry_after_s
        replica.backoff_until = time.monotonic() + min(self.backoff_max_s, max(0.0, pause))


__all__ = ["Replica", "ReplicaSet"]
