"""The agent's exceptions that cross its layers: raised by the tool clients or the pipeline, decided on by the
worker (`tab_agent.worker.runner` maps each to a job outcome). Neutral ground, so that no layer imports another
only for an exception class."""

from __future__ import annotations

from typing import Any


class ToolCallError(Exception):
    """A tool service answered an error envelope or could not be reached after retries (the clients raise it)."""

    def __init__(self, service: str, path: str, status: int | None, code: str, message: str) -> None:
        super().__init__(f"{service}{path}: {status} {code}: {message}")
        self.service = service
        self.path = path
        self.status = status
        self.code = code
        self.message = message

    @property
    def retryable(self) -> bool:
        return self.status is None or self.status in (429, 502, 503, 504)


class JobCancelled(Exception):
    """The job was cancelled through the API while it ran."""


class PipelineFailure(Exception):
    """The method could not produce a box; `code` is the job's machine-readable failure reason."""

    def __init__(self, code: str, message: str, details: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.details = details


__all__ = ["JobCancelled", "PipelineFailure", "ToolCallError"]
