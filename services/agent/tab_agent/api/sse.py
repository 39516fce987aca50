"""A job's Redis stream as server-sent events: replay from the start (or Last-Event-ID), end at the terminal one."""

from __future__ import annotations

from collections.abc import AsyncIterator
from datetime import UTC, datetime

from fastapi.sse import format_sse_event

from tab_agent.jobs.states import is_terminal
from tab_agent.jobs.store import JobNotFound, JobStore, is_terminal_event
from tab_schemas.agent import JobEvent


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
        if not await store.read_events(job_id, after=after, block_ms=int(keepalive_s * 1000)):
            yield format_sse_event(comment="keep-alive")


__all__ = ["job_event_stream"]
