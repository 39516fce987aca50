"""The tool type: name, the paragraph the LLM planner reads, input/output JSON schemas from pydantic models, handler.

Arguments are validated against the input model before a call, so a planner's bad arguments become an error
observation instead of an exception deep inside a handler (smolagents' `validate_tool_arguments`).
"""

from __future__ import annotations

import re
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from pydantic import BaseModel, ValidationError

from tab_schemas.common import StrictModel

if TYPE_CHECKING:
    from tab_agent.pipeline.run import Run

In = TypeVar("In", bound=BaseModel)
Out = TypeVar("Out", bound=BaseModel)
_NAME = re.compile(r"^[a-z][a-z0-9_]{2,63}$")


class ToolUsageError(Exception):
    """A planner asked for something the tool cannot do (unknown tool, bad arguments, missing prerequisite).

    Fed back to the ReAct planner as an error observation; the skill planner never triggers it.
    """

    def __init__(self, code: str, message: str, details: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.details = details or {}

    def as_dict(self) -> dict[str, Any]:
        return {"code": self.code, "message": self.message, **({"details": self.details} if self.details else {})}


class NoArgs(StrictModel):
    """This tool takes no arguments: it reads the job's state."""


@dataclass(frozen=True)
class Tool(Generic[In, Out]):
    name: str
    description: str
    input_model: type[In]
    output_model: type[Out]
    handler: Callable[[Run, In], Awaitable[Out]]
    stage: str
    progress: float

    def describe(self) -> dict[str, Any]:
        """What the ReAct system prompt lists for this tool."""
        return {
            "name": self.name,
            "description": self.description,
            "parameters": self.input_model.model_json_schema(),
            "returns": self.output_model.model_json_schema(),
        }

    def parse_args(self, args: dict[str, Any]) -> In:
        try:
            return self.input_model.model_validate(args)
        except ValidationError as exc:
            errors = [{"field": ".".join(map(str, e["loc"])), "msg": e["msg"]} for e in exc.errors()]
            raise ToolUsageError(
                "invalid_arguments", f"arguments of {self.name} do not match its schema", {"errors": errors}
            ) from exc


class ToolRegistry:
    """The tools both planners drive, in the skill's order (the list is `tab_agent.pipeline.tools`)."""

    def __init__(self) -> None:
        self._tools: dict[str, Tool[Any, Any]] = {}

    def register(self, tool: Tool[Any, Any]) -> None:
        if not _NAME.match(tool.name):
            raise ValueError(f"invalid tool name {tool.name!r}")
        if tool.name in self._tools:
            raise ValueError(f"tool {tool.name!r} registered twice")
        if not tool.description.strip():
            raise ValueError(f"tool {tool.name!r} needs a description")
        self._tools[tool.name] = tool

    def get(self, name: str) -> Tool[Any, Any]:
        try:
            return self._tools[name]
        except KeyError:
            raise ToolUsageError(
                "unknown_tool", f"unknown tool {name!r}; use one of: {', '.join(self._tools)}"
            ) from None

    @property
    def names(self) -> list[str]:
        return list(self._tools)

    def describe(self) -> list[dict[str, Any]]:
        return [t.describe() for t in self._tools.values()]


__all__ = ["NoArgs", "Tool", "ToolRegistry", "ToolUsageError"]
