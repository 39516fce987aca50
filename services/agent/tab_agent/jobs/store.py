"""All Redis access of the agent: job state hashes, event streams, cancel flags, idempotency records.

A job's state is one hash whose fields are the `JobPublic` fields, each JSON-encoded (never pickle), so other
processes and people with `redis-cli` can read it. Status changes go through `transition`, an optimistic
WATCH/MULTI transaction that makes one of the lifecycle's named moves (`tab_agent.jobs.lifecycle`), refusing it
when the current state does not admit it, and appends the status event in the same transaction.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Awaitable, Callable
from datetime import UTC, datetime
from typing import Any, TypeVar

from redis.asyncio import BlockingConnectionPool, Redis
from redis.exceptions import WatchError

from tab_agent.config import Settings
from tab_agent.jobs.keys import Keys
from tab_agent.jobs.lifecycle import IllegalTransition, JobNotFound, Move, is_terminal
from tab_common.auth import OPEN_TENANT
from tab_schemas.agent import JobEvent, JobPublic, JobStatus

log = logging.getLogger(__name__)
T = TypeVar("T")


def _now() -> datetime:
    return datetime.now(UTC)


def _encode(job: JobPublic, fields: set[str] | None = None) -> dict[str, str]:
    """JSON per field; `links` are the API's to compute per answer, never stored."""
    dumped = job.model_dump(mode="json", exclude={"links"})
    return {k: json.dumps(v) for k, v in dumped.items() if fields is None or k in fields}


#: Hash field of the owning tenant; not part of `JobPublic` (a client never sees whose a job is, only its own).
TENANT_FIELD = "_tenant"
#: Longest wait for a pooled Redis connection before a request gives up (503).
POOL_TIMEOUT_S = 5.0


def _decode(raw: dict[str, str]) -> JobPublic:
    return JobPublic.model_validate({k: json.loads(v) for k, v in raw.items() if k != TENANT_FIELD})


def _tenant_of(raw: dict[str, str]) -> str:
    return json.loads(raw[TENANT_FIELD]) if TENANT_FIELD in raw else OPEN_TENANT


#: Longest XREAD block: below redis-py's default 5 s read timeout, or the read fails mid-block.
MAX_BLOCK_MS = 4000


class JobStore:
    """Typed access to the agent's Redis keys; routes and the worker never touch Redis themselves."""

    def __init__(
        self, redis: Redis, keys: Keys, *, events_ttl_s: int, job_ttl_s: int, idempotency_ttl_s: int
    ) -> None:
        self.redis = redis
        self.keys = keys
        self.events_ttl_s = events_ttl_s
        self.job_ttl_s = job_ttl_s
        self.idempotency_ttl_s = idempotency_ttl_s

    @classmethod
    def from_url(cls, url: str, keys: Keys, *, max_connections: int = 64, **ttls: int) -> JobStore:
        """A store on its own bounded pool: when every connection is busy a call waits, then fails (-> 503)."""
        pool = BlockingConnectionPool.from_url(
            url, decode_responses=True, max_connections=max_connections, timeout=POOL_TIMEOUT_S
        )
        return cls(Redis(connection_pool=pool), keys, **ttls)

    async def close(self) -> None:
        await self.redis.aclose()

    async def ping(self) -> bool:
        return bool(await self.redis.ping())

    async def create(self, job: JobPublic, tenant: str = OPEN_TENANT) -> None:
        """Store a new queued job of `tenant`, index it and emit its first status event."""
        seq = await self.redis.incr(self.keys.sequence())
        key = self.keys.job(job.job_id)
        async with self.redis.pipeline(transaction=True) as pipe:
            pipe.hset(key, mapping={**_encode(job), TENANT_FIELD: json.dumps(tenant)})
            pipe.expire(key, self.job_ttl_s)
            pipe.zadd(self.keys.job_index(), {job.job_id: seq})
            pipe.zadd(self.keys.status_index(job.status), {job.job_id: seq})
            pipe.zadd(self.keys.tenant_jobs(tenant), {job.job_id: seq})
            pipe.zadd(self.keys.tenant_jobs(tenant, job.status), {job.job_id: seq})
            self._xadd(pipe, job.job_id, _status_event(job.status, None))
            await pipe.execute()

    async def get(self, job_id: str, tenant: str | None = None) -> JobPublic:
        """The job; with `tenant`, another tenant's job is `JobNotFound` too (its existence is not revealed)."""
        raw = await self.redis.hgetall(self.keys.job(job_id))
        if not raw or (tenant is not None and _tenant_of(raw) != tenant):
            raise JobNotFound(job_id)
        return _decode(raw)

    async def in_flight(self, tenant: str) -> int:
        """The tenant's queued plus running jobs (its quota counts these)."""
        async with self.redis.pipeline(transaction=False) as pipe:
            pipe.zcard(self.keys.tenant_jobs(tenant, JobStatus.queued))
            pipe.zcard(self.keys.tenant_jobs(tenant, JobStatus.running))
            return sum(await pipe.execute())

    async def list(
        self, *, status: JobStatus | None, cursor: float | None, limit: int, tenant: str = OPEN_TENANT
    ) -> tuple[list[JobPublic], float | None]:
        """The tenant's jobs, newest first; `cursor` is the index score of the last job of the previous page."""
        index = self.keys.tenant_jobs(tenant, status)
        upper = f"({cursor}" if cursor is not None else "+inf"
        rows = await self.redis.zrevrangebyscore(index, upper, "-inf", start=0, num=limit + 1, withscores=True)
        jobs: list[JobPublic] = []
        stale: list[str] = []
        for job_id, _ in rows[:limit]:
            try:
                jobs.append(await self.get(job_id, tenant))
            except JobNotFound:
                stale.append(job_id)
        if stale:
            await self.redis.zrem(index, *stale)
        next_cursor = rows[limit - 1][1] if len(rows) > limit else None
        return jobs, next_cursor

    async def transition(
        self,
        job_id: str,
        move: Move,
        *,
        message: str | None = None,
        data: dict[str, Any] | None = None,
        **fields: Any,
    ) -> JobPublic:
        """Make `move` (to `move.target`), set `fields`, and emit the status event, in one transaction.

        Only `tab_agent.jobs.lifecycle` calls this. Raises `JobNotFound`, or `IllegalTransition` when the current
        state does not admit the move (checked under WATCH, so no other writer can slip in between).
        """
        key = self.keys.job(job_id)
        target = move.target

        async def write(pipe: Any, current: JobPublic, tenant: str) -> JobPublic:
            move.check(job_id, current)
            updates = {"status": target, **fields}
            if is_terminal(target):
                updates.setdefault("finished_at", _now())
            updated = current.model_copy(update=updates)
            JobPublic.model_validate(updated.model_dump())
            score = await pipe.zscore(self.keys.job_index(), job_id)
            pipe.multi()
            pipe.hset(key, mapping=_encode(updated, set(updates)))
            pipe.expire(key, self.job_ttl_s)
            pipe.zrem(self.keys.status_index(current.status), job_id)
            pipe.zrem(self.keys.tenant_jobs(tenant, current.status), job_id)
            if score is not None:
                pipe.zadd(self.keys.status_index(target), {job_id: score})
                pipe.zadd(self.keys.tenant_jobs(tenant, target), {job_id: score})
            event = _status_event(target, message, {**(data or {}), "attempts": updated.attempts})
            self._xadd(pipe, job_id, event)
            await pipe.execute()
            return updated

        return await self._watched(job_id, write)

    async def delete_finished(self, job_id: str) -> None:
        """Remove a finished job's state, index entries, events and cancel flag in one transaction.

        Raises `JobNotFound`, or `IllegalTransition` (current -> current) when the job is still active.
        """

        async def remove(pipe: Any, current: JobPublic, tenant: str) -> None:
            if not is_terminal(current.status):
                raise IllegalTransition(job_id, current.status, current.status)
            pipe.multi()
            pipe.delete(self.keys.job(job_id), self.keys.events(job_id), self.keys.cancel(job_id))
            pipe.zrem(self.keys.job_index(), job_id)
            pipe.zrem(self.keys.status_index(current.status), job_id)
            pipe.zrem(self.keys.tenant_jobs(tenant), job_id)
            pipe.zrem(self.keys.tenant_jobs(tenant, current.status), job_id)
            await pipe.execute()

        await self._watched(job_id, remove)

    async def _watched(self, job_id: str, act: Callable[[Any, JobPublic, str], Awaitable[T]]) -> T:
        """Run `act(pipe, current, tenant)` under WATCH of the job's hash, again whenever another writer got there
        first."""
        key = self.keys.job(job_id)
        async with self.redis.pipeline(transaction=True) as pipe:
            while True:
                try:
                    await pipe.watch(key)
                    raw = await pipe.hgetall(key)
                    if not raw:
                        raise JobNotFound(job_id)
                    return await act(pipe, _decode(raw), _tenant_of(raw))
                except WatchError:
                    continue

    async def update(self, job_id: str, **fields: Any) -> None:
        """Set non-status fields (stage, progress, timings, accounting) of an existing job."""
        if "status" in fields:
            raise ValueError("status changes go through transition()")
        current = await self.get(job_id)
        updated = current.model_copy(update=fields)
        JobPublic.model_validate(updated.model_dump())
        await self.redis.hset(self.keys.job(job_id), mapping=_encode(updated, set(fields)))

    async def emit(
        self,
        job_id: str,
        type: str,
        *,
        stage: str | None = None,
        message: str | None = None,
        data: dict[str, Any] | None = None,
    ) -> str:
        """Append one event to the job's stream; returns its stream id."""
        event = {"type": type, "ts": _now().isoformat(), "stage": stage, "message": message, "data": data or {}}
        async with self.redis.pipeline(transaction=True) as pipe:
            self._xadd(pipe, job_id, event)
            event_id, _ = await pipe.execute()
        return str(event_id)

    async def read_events(self, job_id: str, *, after: str | None, block_ms: int | None) -> list[JobEvent]:
        """Events after stream id `after` (all when None); blocks up to `block_ms` when none is there yet."""
        stream = self.keys.events(job_id)
        if block_ms is None:
            rows = await self.redis.xrange(stream, min=f"({after}" if after else "-", max="+")
        else:
            answer = await self.redis.xread({stream: after or "0-0"}, block=min(block_ms, MAX_BLOCK_MS))
            rows = answer[0][1] if answer else []
        return [JobEvent.model_validate({"id": rid, **json.loads(fields["event"])}) for rid, fields in rows]

    async def request_cancel(self, job_id: str) -> None:
        await self.redis.set(self.keys.cancel(job_id), "1", ex=self.job_ttl_s)

    async def cancel_requested(self, job_id: str) -> bool:
        return bool(await self.redis.exists(self.keys.cancel(job_id)))

    async def claim_idempotency(
        self, key: str, job_id: str, fingerprint: str, tenant: str = OPEN_TENANT
    ) -> tuple[str, str] | None:
        """Bind the tenant's `key` to (job_id, fingerprint) unless already bound; returns the existing binding."""
        record = json.dumps({"job_id": job_id, "fingerprint": fingerprint})
        name = self.keys.idempotency(tenant, key)
        if await self.redis.set(name, record, nx=True, ex=self.idempotency_ttl_s):
            return None
        existing = await self.redis.get(name)
        if existing is None:
            return await self.claim_idempotency(key, job_id, fingerprint, tenant)
        parsed = json.loads(existing)
        return str(parsed["job_id"]), str(parsed["fingerprint"])

    def _xadd(self, pipe: Any, job_id: str, event: dict[str, Any]) -> None:
        stream = self.keys.events(job_id)
        pipe.xadd(stream, {"event": json.dumps(event)})
        pipe.expire(stream, self.events_ttl_s)


def make_store(settings: Settings, max_connections: int | None = None) -> JobStore:
    """The store of the API, the worker and the retention job, each on its own Redis pool (default size
    `redis_max_connections`; the API's event streams get another)."""
    return JobStore.from_url(
        settings.redis_url, Keys(settings.key_prefix), events_ttl_s=settings.events_ttl_s,
        job_ttl_s=settings.job_ttl_s, idempotency_ttl_s=settings.idempotency_ttl_s,
        max_connections=max_connections or settings.redis_max_connections,
    )


def _status_event(status: JobStatus, message: str | None, data: dict[str, Any] | None = None) -> dict[str, Any]:
    body = {"status": status.value, "terminal": is_terminal(status), **(data or {})}
    return {"type": "status", "ts": _now().isoformat(), "stage": None, "message": message, "data": body}


def is_terminal_event(event: JobEvent) -> bool:
    """The last event of a job's stream: a status event into a terminal state."""
    return event.type == "status" and bool(event.data.get("terminal"))


__all__ = ["TENANT_FIELD", "JobNotFound", "JobStore", "is_terminal_event", "make_store"]
