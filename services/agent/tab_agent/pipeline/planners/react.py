"""The `react` planner: the paper's Thought/Action loop through vlm-proxy /v1/chat, at most `max_steps` steps.

Faults in the model's output (no action, bad JSON, unknown tool, bad arguments, a method failure) become the
next observation and the loop goes on; our own faults (a service down) propagate. The box is the bbox tool's
result in the typed state, never text scraped from the chat.
"""

from __future__ import annotations

import json
import re
from functools import lru_cache
from importlib import resources

import jinja2

from tab_agent.pipeline.context import PipelineFailure
from tab_agent.pipeline.endpoints import VLM_CHAT
from tab_agent.pipeline.planners.react_reply import ReplyError, Terminal, parse_reply
from tab_agent.pipeline.planners.skill import SKILL, switches
from tab_agent.pipeline.registry import ToolRegistry
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.state import PipelineState
from tab_schemas.errors import ABORT_CODES
from tab_schemas.vlm import ChatMessage, ChatRequest, ChatResponse

_CODE = re.compile(r"[a-z_]+")


_ENV = jinja2.Environment(undefined=jinja2.StrictUndefined, autoescape=False, keep_trailing_newline=True,
                          trim_blocks=True, lstrip_blocks=True)


def _template(name: str) -> jinja2.Template:
    return _ENV.from_string(resources.files("tab_agent.pipeline.planners").joinpath("prompts", name).read_text())


@lru_cache(maxsize=1)
def skill_text() -> str:
    """The authors' skill (SKILL.md) with its steps rendered from `SKILL`."""
    return _template("skill.md.j2").render(steps=SKILL)


def system_prompt(registry: ToolRegistry) -> str:
    """The paper's agent system prompt, with the skill and the tools rendered as JSON."""
    return _template("react_system.md.j2").render(
        skill=skill_text(), tools_json=json.dumps(registry.describe(), indent=1), tool_names=", ".join(registry.names)
    )


def user_prompt(state: PipelineState) -> str:
    """The task, plus the switches the skill's conditional steps depend on, as JSON."""
    settings: dict[str, object] = {**switches(state.options), "threshold_ladder": state.ladder()}
    return (f"The scene_id is {state.scene.scene_id}. The query is: {state.request.query}\n"
            f"Settings: {json.dumps(settings)}")


async def run_react(run: Run) -> None:
    """Loop until Finish with a box, Abort, or the step bound (`max_steps_reached`)."""
    messages = [ChatMessage(role="system", content=system_prompt(run.registry)),
                ChatMessage(role="user", content=user_prompt(run.state))]
    for _ in range(run.state.options.max_steps):
        with run.meter.stage("planner"):
            chat = await run.meter.call("vlm", VLM_CHAT, ChatRequest(messages=messages, stop=["\nObservation:"]),
                                        ChatResponse)
        reply = chat.content
        messages.append(ChatMessage(role="assistant", content=reply))
        action = parse_reply(reply)
        if isinstance(action, ReplyError):
            record = run.trace.new_step(action.thought, reply.strip()[-200:], raw_reply=reply,
                                        error={"code": action.code, "message": action.message})
        elif isinstance(action, Terminal):
            if action.kind == "Abort":
                code = next(iter(_CODE.findall(action.text)), "")
                run.trace.new_step(action.thought, f"Abort[{action.text}]", raw_reply=reply)
                code = code if code in ABORT_CODES else "aborted"  # anything else an Abort names
                raise PipelineFailure(code, f"the planner aborted: {action.text}")
            if run.state.bbox is not None:
                run.trace.new_step(action.thought, f"Finish[{action.text}]", raw_reply=reply)
                return
            record = run.trace.new_step(action.thought, f"Finish[{action.text}]", raw_reply=reply, error={
                "code": "no_box_yet", "message": "Finish came before calculate_bbox produced a box; go on."})
        else:
            try:
                record = await run.invoke(action.name, action.args, action.thought, raw_reply=reply)
            except PipelineFailure:
                record = run.trace.steps[-1]
        messages.append(ChatMessage(role="user", content=f"Observation: {record.observation_text()}"))
    raise PipelineFailure("max_steps_reached", f"no Finish within {run.state.options.max_steps} steps")


__all__ = ["run_react", "skill_text", "system_prompt", "user_prompt"]
