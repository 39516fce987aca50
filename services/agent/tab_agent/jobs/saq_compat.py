"""Every override of saq internals, in one place: a sweeper that can neither lose a job nor take a healthy one,
writes that only the owning attempt makes, and a pub/sub reader that backs off.

These override private methods of `saq.queue.redis.RedisQueue` (`sweep`, `_update`, `_retry`, `_finish`) and
`PubSubMultiplexer._start`, as saq `SAQ_VERSION` writes them; `tests/agent/test_lifecycle.py` fails when the
installed saq differs, so an upgrade re-reads saq's versions of these methods first.

Why not saq's own sweep: it first *aborts* a stuck job (which removes it from the active list and the
incomplete set), waits for an acknowledgement, and only then requeues or finishes it. Anything that stops the
sweeper in that window (an exception, the sweeping worker being stopped or killed, a wedged pub/sub wait)
leaves the job in no saq list, so no later sweep ever sees it again: with two stuck jobs, the second one was
lost that way. saq also sweeps every non-ACTIVE job in the active list, which includes a healthy job that a
live worker has just dequeued and is about to mark ACTIVE.

This sweeper instead decides and acts on one job in a single WATCH/MULTI transaction on the job's record: the
job leaves the active list in the same transaction that puts it back on the queue (or finishes it), so a
sweeper that dies at any point leaves the job where the next sweep finds it. A job counts as orphaned when
nobody has written its record for `orphan_after_s`: for an ACTIVE job its heartbeat (`touched`) says so; a job
in any other state in the active list must be seen unchanged by sweeps that far apart.

The public job state is not this module's: the sweeper hands each decision to its `on_swept` hook
(`tab_agent.jobs.lifecycle.sweep`). A worker that was merely starved (not dead) may still hold a swept job; it
must not overwrite the next attempt's saq record, so saq writes of a job go through `_write_if_owner`
(`may_write`), as the public state is guarded by `lifecycle.owns`.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import time
from collections.abc import Awaitable, Callable
from typing import Any

from redis.asyncio import Redis
from redis.asyncio.client import Pipeline
from redis.exceptions import WatchError
from saq import Job, Status
from saq.queue.redis import PubSubMultiplexer, RedisQueue
from saq.utils import millis, now

log = logging.getLogger(__name__)

#: The saq release whose internals the overrides below were written against.
SAQ_VERSION = "0.26.4"

#: Called with (job key, swept attempt, retrying): before saq lets go of a job on its last attempt (a sweeper
#: dying in between sweeps it again), after the requeue otherwise.
SweepHook = Callable[[str, int, bool], Awaitable[object]]

# The active list, read only by the sweeper holding the lock (one sweep per interval across all workers).
_LOCKED_ACTIVE = """
if redis.call('SET', KEYS[1], 1, 'NX', 'EX', ARGV[1]) then
    return redis.call('LRANGE', KEYS[2], 0, -1)
end
return {}
"""


def may_write(job: Job, stored: Job) -> bool:
    """A worker may write a job's record when it claims a new attempt or owns the current one."""
    if job.attempts > stored.attempts:
        return True
    return job.attempts == stored.attempts and job.worker_id == stored.worker_id


class _BackoffMultiplexer(PubSubMultiplexer):
    """saq's pub/sub reader, but it pauses after an error instead of spinning.

    saq's loop retries `get_message` at once; once Redis is gone that call fails without ever suspending, so
    the loop starves the event loop: cancellation is never delivered and shutdown hangs.
    """

    async def _start(self) -> None:
        await self.pubsub.psubscribe(f"{self.prefix}*")
        while True:
            try:
                message = await self.pubsub.get_message(timeout=None)  # type: ignore[arg-type]
                if message and message["type"] == "pmessage":
                    message["channel"] = message["channel"].decode("utf-8")
                    self.publish(message["channel"], message)
            except asyncio.CancelledError:
                return
            except Exception:
                log.warning("pub/sub read failed; retrying in 0.5 s", exc_info=True)
                await asyncio.sleep(0.5)


class GroundingQueue(RedisQueue):
    """saq's Redis queue with a crash-safe sweeper that reports its decisions to `on_swept`."""

    def __init__(
        self, redis: Redis, *, name: str, on_swept: SweepHook, orphan_after_s: float, swept_error: str
    ) -> None:
        super().__init__(redis, name=name, swept_error_message=swept_error)
        self._pubsub = _BackoffMultiplexer(redis.pubsub(), prefix=self._pubsub.prefix)
        self.on_swept = on_swept
        self.orphan_after_s = orphan_after_s
        self._sightings = self.namespace("sightings")
        self._locked_active = redis.register_script(_LOCKED_ACTIVE)

    async def connect(self) -> None:
        """Keep one standing subscription on saq's pub/sub multiplexer.

        Without it the multiplexer closes and reopens its Redis pub/sub connection whenever its last listener
        leaves; a reopen cancelled mid-subscribe wedged its listeners for good.
        """
        await super().connect()
        self._standing = await self._pubsub.subscribe(self.job_id("__standing__"))

    async def disconnect(self) -> None:
        """Stop the pub/sub reader and wait for it before the connections close under it."""
        reader = self._pubsub._daemon_task
        await self._pubsub.close()
        if reader is not None:
            await asyncio.gather(reader, return_exceptions=True)
        await super().disconnect()

    async def sweep(self, lock: int = 60, abort: float = 5.0) -> list[str]:
        """Requeue (or, on the last attempt, fail) every orphaned job of the active list; `abort` is unused."""
        ids: list[bytes] = await self._locked_active(keys=[self._sweep, self._active], args=[lock])
        swept = [job_id.decode() for job_id in ids if await self._sweep_one(job_id)]
        seen = set(ids)
        stale = [k for k in await self.redis.hkeys(self._sightings) if k not in seen]
        if stale:
            await self.redis.hdel(self._sightings, *stale)
        return swept

    async def _sweep_one(self, job_id: bytes) -> bool:
        async with self.redis.pipeline(transaction=True) as pipe:
            while True:
                try:
                    await pipe.watch(job_id)
                    raw = await pipe.get(job_id)
                    job = self.deserialize(raw)
                    if job is None:
                        pipe.multi()
                        pipe.lrem(self._active, 0, job_id).zrem(self._incomplete, job_id).hdel(self._sightings, job_id)
                        await pipe.execute()
                        log.info("swept missing job %s", job_id.decode())
                        return True
                    if not await self._orphaned(job, raw):
                        await pipe.reset()
                        return False
                    swept_attempt = job.attempts
                    if not job.retryable:
                        await self.on_swept(job.key, swept_attempt, False)
                    pipe.multi()
                    self._requeue_or_finish(pipe, job)
                    await pipe.execute()
                    break
                except WatchError:
                    continue
        if job.status == Status.QUEUED:
            await self.on_swept(job.key, swept_attempt, True)
        log.info("swept job %s (attempt %d): %s", job.key, swept_attempt, job.status.value)
        return True

    async def _orphaned(self, job: Job, raw: bytes) -> bool:
        if job.status in (Status.ACTIVE, Status.ABORTING):
            return job.stuck
        digest = hashlib.sha1(raw).hexdigest()
        seen = await self.redis.hget(self._sightings, job.id)
        record = json.loads(seen) if seen else None
        if record is None or record["digest"] != digest:
            await self.redis.hset(self._sightings, job.id, json.dumps({"digest": digest, "since": now()}))
            return False
        return bool(now() - record["since"] >= millis(self.orphan_after_s))

    def _requeue_or_finish(self, pipe: Pipeline, job: Job) -> None:
        """saq's retry / finish(ABORTED) of `job`, as commands of one transaction."""
        pipe.lrem(self._active, 0, job.id).hdel(self._sightings, job.id)
        job.error, job.worker_id, job.touched = self.swept_error_message, None, now()
        if job.retryable:
            job.status, job.started, job.completed, job.progress = Status.QUEUED, 0, 0, 0.0
            delay = job.next_retry_delay()
            pipe.lrem(self._queued, 0, job.id)
            if delay:
                pipe.zadd(self._incomplete, {job.id: time.time() + delay})
            else:
                pipe.zadd(self._incomplete, {job.id: job.scheduled}).rpush(self._queued, job.id)
            pipe.set(job.id, self.serialize(job))
        else:
            job.status, job.completed = Status.ABORTED, now()
            pipe.zrem(self._incomplete, job.id)
            if job.ttl > 0:
                pipe.setex(job.id, job.ttl, self.serialize(job))
            else:
                pipe.set(job.id, self.serialize(job))
        pipe.publish(job.id, job.status)

    async def _write_if_owner(self, job: Job, build: Callable[[Pipeline, Job | None], None]) -> bool:
        """Run `build`'s commands on the job's record unless a later attempt (or the sweeper) took it over."""
        async with self.redis.pipeline(transaction=True) as pipe:
            while True:
                try:
                    await pipe.watch(job.id)
                    stored = self.deserialize(await pipe.get(job.id))
                    if stored is not None and not may_write(job, stored):
                        await pipe.reset()
                        log.warning("dropped a stale write of job %s attempt %d", job.key, job.attempts)
                        return False
                    pipe.multi()
                    build(pipe, stored)
                    await pipe.execute()
                    return True
                except WatchError:
                    continue

    async def _update(self, job: Job, status: Status | None = None, **kwargs: Any) -> None:
        def build(pipe: Pipeline, stored: Job | None) -> None:
            job.status = status or (stored.status if stored else job.status)
            pipe.set(job.id, self.serialize(job)).publish(job.id, job.status)

        await self._write_if_owner(job, build)

    async def _retry(self, job: Job, error: str | None) -> None:
        def build(pipe: Pipeline, _stored: Job | None) -> None:
            delay = job.next_retry_delay()
            pipe.lrem(self._active, 1, job.id).lrem(self._queued, 1, job.id)
            if delay:
                pipe.zadd(self._incomplete, {job.id: time.time() + delay})
            else:
                pipe.zadd(self._incomplete, {job.id: job.scheduled}).rpush(self._queued, job.id)
            pipe.set(job.id, self.serialize(job)).publish(job.id, job.status)

        await self._write_if_owner(job, build)

    async def _finish(self, job: Job, status: Status, *, result: Any = None, error: str | None = None) -> None:
        def build(pipe: Pipeline, _stored: Job | None) -> None:
            pipe.lrem(self._active, 1, job.id).zrem(self._incomplete, job.id)
            if job.ttl > 0:
                pipe.setex(job.id, job.ttl, self.serialize(job))
            elif job.ttl == 0:
                pipe.set(job.id, self.serialize(job))
            else:
                pipe.delete(job.id)
            pipe.publish(job.id, job.status)

        await self._write_if_owner(job, build)


__all__ = ["SAQ_VERSION", "GroundingQueue", "SweepHook", "may_write"]
