"""Choosing a replica of a tool service: least requests in flight, round-robin on ties, failing ones backed off.

With `docker compose up --scale vision=N` every replica answers to one DNS name; a replica set built with a
resolver expands each configured URL's host into all its addresses (re-resolved periodically), so the
replicas are spread and backed off one by one instead of as a single name.
"""

from __future__ import annotations

import asyncio
import ipaddress
import itertools
import socket
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from urllib.parse import urlsplit, urlunsplit

Resolver = Callable[[str], Awaitable[list[str]]]


async def system_resolver(host: str) -> list[str]:
    """Every TCP address of `host`, sorted (the event loop's getaddrinfo)."""
    infos = await asyncio.get_running_loop().getaddrinfo(host, None, type=socket.SOCK_STREAM)
    return sorted({str(info[4][0]) for info in infos})


def with_host(url: str, address: str) -> str:
    """`url` with its host replaced by `address` (IPv6 in brackets), port and path kept."""
    parts = urlsplit(url)
    host = f"[{address}]" if ":" in address else address
    netloc = f"{host}:{parts.port}" if parts.port else host
    return urlunsplit((parts.scheme, netloc, parts.path, parts.query, parts.fragment))


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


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

    def __init__(
        self,
        urls: list[str],
        *,
        backoff_s: float,
        backoff_max_s: float,
        resolver: Resolver | None = None,
        resolve_every_s: float = 10.0,
    ) -> None:
        if not urls:
            raise ValueError("a replica set needs at least one URL")
        self.seeds = [url.rstrip("/") for url in urls]
        self.replicas = [Replica(url) for url in self.seeds]
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self._turn = itertools.count()
        self._resolver = resolver
        self._resolve_every_s = resolve_every_s
        self._next_resolve = 0.0

    async def refresh(self) -> None:
        """Re-expand the configured URLs into one replica per resolved address, keeping known replicas' state.

        A name that does not resolve keeps its URL as is, so the call fails (and is backed off) as before.
        """
        now = time.monotonic()
        if self._resolver is None or now < self._next_resolve:
            return
        self._next_resolve = now + self._resolve_every_s
        urls: list[str] = []
        for seed in self.seeds:
            host = urlsplit(seed).hostname or ""
            try:
                addresses = [] if _is_ip(host) else await self._resolver(host)
            except OSError:
                addresses = []
            urls += [with_host(seed, a) for a in addresses] or [seed]
        known = {r.url: r for r in self.replicas}
        self.replicas = [known.get(url) or Replica(url) for url in dict.fromkeys(urls)]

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


__all__ = ["Replica", "ReplicaSet", "Resolver", "system_resolver", "with_host"]
