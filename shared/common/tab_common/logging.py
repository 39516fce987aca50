"""Structured logs that carry the job and request ids, formatted by structlog.

The code logs through the standard `logging` module; structlog's `ProcessorFormatter` turns each record into one
JSON object (`ts`, `level`, `logger`, `msg`, `service`, `job_id`, `request_id`, any `extra=` fields,
`exception`), or a readable line with `log_json` off. The ids are structlog context variables: a service's
middleware binds the request's `X-Request-Id` (and `X-Job-Id`) for the request's lifetime, the agent's worker
binds the job's id and the request id of the POST that submitted it, and the agent's tool clients send that
request id on every call, so one grep follows a job through the API, the worker and every service.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO

import structlog
from structlog.types import EventDict, WrappedLogger

JOB_ID_HEADER = "X-Job-Id"
REQUEST_ID_HEADER = "X-Request-Id"
#: The context keys every line carries (None when unbound).
IDS = ("job_id", "request_id")


@contextmanager
def bound_ids(**ids: str | None) -> Iterator[None]:
    """Bind `job_id` and/or `request_id` for the lines logged (and the tool calls made) inside the block."""
    unknown = set(ids) - set(IDS)
    if unknown:
        raise ValueError(f"unknown log context keys: {sorted(unknown)}")
    with structlog.contextvars.bound_contextvars(**ids):
        yield


def current_request_id() -> str | None:
    """The request id bound here, to pass on to the next service."""
    value = structlog.contextvars.get_contextvars().get("request_id")
    return str(value) if value is not None else None


def _record_fields(service: str) -> structlog.types.Processor:
    def add(_: WrappedLogger, __: str, event: EventDict) -> EventDict:
        record: logging.LogRecord = event["_record"]
        event["level"] = record.levelname
        event["logger"] = record.name
        event.setdefault("service", service)
        for key in IDS:
            event.setdefault(key, None)
        return event

    return add


def formatter(service: str, json_lines: bool = True) -> structlog.stdlib.ProcessorFormatter:
    """The formatter of every handler we install: stdlib records through structlog's processors."""
    render: list[structlog.types.Processor] = (
        [structlog.processors.EventRenamer("msg"), structlog.processors.JSONRenderer(default=str)] if json_lines
        else [structlog.dev.ConsoleRenderer(colors=False)]
    )
    return structlog.stdlib.ProcessorFormatter(
        foreign_pre_chain=[
            structlog.contextvars.merge_contextvars,
            structlog.stdlib.ExtraAdder(),
            _record_fields(service),
            structlog.processors.TimeStamper(fmt="iso", utc=True, key="ts"),
        ],
        processors=[
            structlog.stdlib.ProcessorFormatter.remove_processors_meta,
            structlog.processors.format_exc_info,
            *render,
        ],
    )


class _Installed(logging.StreamHandler):  # type: ignore[type-arg]
    """The handler `configure_logging` installs, recognised when it is called again."""


def handler(service: str, stream: IO[str] | None = None, json_lines: bool = True) -> logging.Handler:
    """A stream handler (stderr by default) with our formatter; the context is read when a line is emitted."""
    out = _Installed(stream or sys.stderr)
    out.setFormatter(formatter(service, json_lines))
    return out


def configure_logging(service: str, level: str = "INFO", json_lines: bool = True) -> None:
    """Install one stderr handler on the root logger (idempotent)."""
    root = logging.getLogger()
    for existing in list(root.handlers):
        if isinstance(existing, _Installed):
            root.removeHandler(existing)
    root.addHandler(handler(service, json_lines=json_lines))
    root.setLevel(level.upper())
    logging.getLogger("tab").info("logging configured", extra={"service": service})


__all__ = ["IDS", "JOB_ID_HEADER", "REQUEST_ID_HEADER", "bound_ids", "configure_logging", "current_request_id",
           "formatter", "handler"]
