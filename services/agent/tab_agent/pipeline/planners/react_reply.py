"""Parse one ReAct reply into a tool call, Finish, Abort, or a `ReplyError` the loop turns into an observation."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

_THOUGHT = re.compile(r"Thought:\s*(.*?)(?=\n\s*Action:|\Z)", re.S)
_ACTION = re.compile(r"Action:\s*(.*)", re.S)
_TERMINAL = re.compile(r"^(Finish|Abort)\[(.*)\]\s*$", re.S)
_CALL = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\((.*)\)\s*$", re.S)


@dataclass(frozen=True)
class ToolCall:
    thought: str
    name: str
    args: dict[str, Any]


@dataclass(frozen=True)
class Terminal:
    thought: str
    kind: str
    text: str


@dataclass(frozen=True)
class ReplyError:
    """What was wrong with the reply and how to retry, written for the model to read."""

    thought: str
    code: str
    message: str


def parse_reply(reply: str) -> ToolCall | Terminal | ReplyError:
    thought_m = _THOUGHT.search(reply)
    thought = thought_m.group(1).strip() if thought_m else ""
    action_m = _ACTION.search(reply)
    if action_m is None:
        return ReplyError(thought, "no_action", "Your reply has no 'Action:' line. Reply with one Thought and one "
                          "Action: a tool call `tool_name({json})`, `Finish[...]` or `Abort[...]`.")
    action = action_m.group(1).strip().split("\nObservation:")[0].strip()
    terminal = _TERMINAL.match(action)
    if terminal:
        return Terminal(thought, terminal.group(1), terminal.group(2).strip())
    call = _CALL.match(action)
    if call is None:
        return ReplyError(thought, "invalid_action", f"Cannot read the action {action[:120]!r}. Write it as "
                          "`tool_name({\"arg\": value})`, `Finish[...]` or `Abort[...]`.")
    raw = call.group(2).strip() or "{}"
    try:
        args = json.loads(raw)
    except json.JSONDecodeError as exc:
        return ReplyError(thought, "invalid_json", f"The arguments of {call.group(1)} are not valid JSON "
                          f"({exc.msg} at char {exc.pos}). Pass one JSON object, e.g. {{\"threshold\": 0.5}}.")
    if not isinstance(args, dict):
        return ReplyError(thought, "invalid_json", f"The arguments of {call.group(1)} must be a JSON object.")
    return ToolCall(thought, call.group(1), args)


__all__ = ["ReplyError", "Terminal", "ToolCall", "parse_reply"]
