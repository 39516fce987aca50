"""Structured logs that carry the job id: a contextvar set from the `X-Job-Id` header or by the worker."""

from __future__ import annotations

import json
import logging
import sys
from contextvars import ContextVar
from datetime import UTC, datetime
from typing import TextIO

job_id_var: ContextVar[str | None] = ContextVar("job_id", default=None)
request_id_var: ContextVar[str | None] = ContextVar("request_id", default=None)

JOB_ID_HEADER = "X-Job-Id"
REQUEST_ID_HEADER = "X-Request-Id"


class _ContextFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        record.job_id = job_id_var.get()
        record.request_id = request_id_var.get()
        return True


class JsonFormatter(logging.Formatter):
    """One JSON object per line: ts, level, logger, msg, job_id, request_id and any `extra=` fields."""

    _skip = frozenset(vars(logging.LogRecord("", 0, "", 0, "", (), None))) | {"message", "job_id", "request_id"}

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "ts": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "msg": record.getMessage(),
            "job_id": getattr(record, "job_id", None),
            "request_id": getattr(record, "request_id", None),
        }
        out.update({k: v for k, v in vars(record).items() if k not in self._skip})
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


class _TabHandler(logging.StreamHandler[TextIO]):
    """Our stderr handler, told apart from others so a second `configure_logging` replaces it."""


def configure_logging(service: str, level: str = "INFO", json_lines: bool = True) -> None:
    """Install one stderr handler on the root logger (idempotent)."""
    root = logging.getLogger()
    for handler in list(root.handlers):
        if isinstance(handler, _TabHandler):
            root.removeHandler(handler)
    handler = _TabHandler(sys.stderr)
    handler.addFilter(_ContextFilter())
    fmt = "%(asctime)s %(levelname)s %(name)s [job=%(job_id)s] %(message)s"
    handler.setFormatter(JsonFormatter() if json_lines else logging.Formatter(fmt))
    root.addHandler(handler)
    root.setLevel(level.upper())
    logging.getLogger("tab").info("logging configured", extra={"service": service})


__all__ = ["JOB_ID_HEADER", "REQUEST_ID_HEADER", "JsonFormatter", "configure_logging", "job_id_var", "request_id_var"]
