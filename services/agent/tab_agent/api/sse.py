"""A job's Redis stream as server-sent events: replay from the start (or Last-Event-ID), end at the terminal one."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from datetime import UTC, datetime

from fastapi.sse import format_sse_event

from tab_agent.jobs.lifecycle import is_terminal
from tab_agent.jobs.store import JobNotFound, JobStore, is_terminal_event
from tab_common.errors import Unavailable
from tab_schemas.agent import JobEvent

#: How often an idle stream looks for new events. Polls are short reads (no connection is held between
#: them), so a few hundred streams share a small Redis pool; events arrive at most this late.
POLL_S = 0.25


class StreamSlot:
    """One open stream's place in `StreamSlots`; released once, whichever comes first: the stream ending,
    the client leaving, or the response finishing without ever starting the stream."""

    def __init__(self, slots: StreamSlots) -> None:
        self._slots = slots
        self._held = True

    def release(self) -> None:
        if self._held:
            self._held = False
            self._slots.open -= 1

    async def wrap(self, stream: AsyncIterator[bytes]) -> AsyncIterator[bytes]:
        try:
            async for frame in stream:
                yield frame
        finally:
            self.release()


class StreamSlots:
    """A bound on the event streams one API process keeps open: beyond it, a clear 503 with Retry-After."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.open = 0

    def acquire(self) -> StreamSlot:
        if self.open >= self.limit:
            raise Unavailable(f"{self.limit} event streams are open on this replica; retry or poll the job",
                              code="too_many_streams", retry_after_s=5)
        self.open += 1
        return StreamSlot(self)


def _frame(event: JobEvent) -> bytes:
    return format_sse_event(data_str=event.model_dump_json(), event=event.type, id=event.id)


async def job_event_stream(store: JobStore, job_id: str, after: str | None, keepalive_s: float) -> AsyncIterator[bytes]:
    """Yield SSE frames (`event:` type, `id:` stream id, `data:` JobEvent JSON) until the job's terminal event.

    A finished job whose stream has expired still ends the stream with one synthesised terminal status event.
    """
    sent = after is not None
    while True:
        events = await store.read_events(job_id, after=after, block_ms=None)
        for event in events:
            yield _frame(event)
            after, sent = event.id, True
            if is_terminal_event(event):
                return
        try:
            job = await store.get(job_id)
        except JobNotFound:
            return
        if is_terminal(job.status):
            # The terminal transition may have appended its events after the read above: drain them first.
            for event in await store.read_events(job_id, after=after, block_ms=None):
                yield _frame(event)
                if is_terminal_event(event):
                    return
                sent = True
            if not sent:
                final = JobEvent(
                    id="0-0", type="status", ts=datetime.now(UTC), message="event stream expired",
                    data={"status": job.status.value, "terminal": True},
                )
                yield format_sse_event(data_str=final.model_dump_json(), event=final.type)
            return
        if not await _wait_for_events(store, job_id, after, keepalive_s):
            yield format_sse_event(comment="keep-alive")


async def _wait_for_events(store: JobStore, job_id: str, after: str | None, timeout_s: float) -> bool:
    """True once events after `after` exist, False after `timeout_s` without."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while loop.time() < deadline:
        await asyncio.sleep(POLL_S)
        if await store.read_events(job_id, after=after, block_ms=None):
            return True
    return False


__all__ = ["POLL_S", "StreamSlot", "StreamSlots", "job_event_stream"]
