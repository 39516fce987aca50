"""The simulated VLM's ReAct policy: what an LLM that follows the skill would reply at each planner step.

It reads only the chat (the settings line of the task message, its own previous actions and the observations) and
takes the skill's steps and fallbacks in order, so its tool calls equal those of the agent's deterministic `skill`
planner. A seeded, configurable share of replies is malformed (no action, bad JSON, unknown tool) to exercise the
planner's error observations. This is a test double, not a model.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import random
import re
from typing import TYPE_CHECKING, Any

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from tab_schemas.errors import ABORT_CODES

if TYPE_CHECKING:
    from tab_sim.vlm.knowledge import SimKnowledge

_SETTINGS = re.compile(r"Settings:\s*(\{.*\})")
_ACTION = re.compile(r"Action:\s*([A-Za-z_][A-Za-z0-9_]*)\((.*)\)\s*$", re.S)
_OBSERVATION = "Observation:"
_THOUGHTS = {
    "query_parse": "I begin the 3D Visual Grounding pipeline: parse the query into target class, attributes, "
                   "conditions and scene feature.",
    "read_image_files": "The query is parsed. Next I initialize the image registry of the scene.",
    "object_filter": "Coarse filtering keeps the frames that contain the target class.",
    "vlm_filter": "Fine filtering checks the scene feature on the coarse frames.",
    "vlm_score": "I score and rank the remaining frames against the query.",
    "argmax_image_and_seg_id": "I select the best view and the target's object id.",
    "segment_target_in_reference": "I isolate the target in the reference view.",
    "vlm_frame_expansion": "I expand the target temporally, forward and backward.",
    "expand_from_secondary_view": "I expand from a distant, high-scoring secondary view.",
    "segment_all_target_object": "I collect the target masks of every verified frame.",
    "reconstruct_point_cloud": "I reconstruct the target's point cloud from the mask set.",
    "centroid_complete": "I expand geometrically: project the centroid into the other frames.",
    "calculate_bbox": "I compute the 3D bounding box of the cloud.",
}


class PolicySettings(BaseSettings):
    """Knobs of the simulated planner (env prefix TAB_SIMVLM_)."""

    model_config = SettingsConfigDict(env_prefix="TAB_SIMVLM_", extra="ignore")

    planner_error_rate: float = Field(
        default=0.0, ge=0, le=1, description="Probability a planner reply is malformed (never twice in a row)."
    )
    seed: int = Field(default=0, description="Seed of the malformed-reply draws (with the chat content).")


def next_reply(messages: list[dict[str, str]], knowledge: SimKnowledge | None = None,
               settings: PolicySettings | None = None) -> str:
    """The next Thought/Action for this chat; `knowledge` is unused: the skill is followed from observations."""
    settings = settings or PolicySettings()
    steps = _history(messages)
    rng = random.Random(int.from_bytes(hashlib.sha256(
        json.dumps([settings.seed, messages], sort_keys=True).encode()).digest()[:8], "big"))
    last_failed = bool(steps) and steps[-1][2].get("ok") is False
    if not last_failed and rng.random() < settings.planner_error_rate:
        return _malformed(rng)
    return _decide(_settings(messages), steps)


def _settings(messages: list[dict[str, str]]) -> dict[str, Any]:
    for m in messages:
        if m["role"] == "user":
            found = _SETTINGS.search(m["content"])
            if found:
                return dict(json.loads(found.group(1)))
    return {"ste": True, "mge": True, "secondary_view": False, "threshold_ladder": [0.5, 0.4, 0.3, 0.2]}


def _history(messages: list[dict[str, str]]) -> list[tuple[str | None, dict[str, Any], dict[str, Any]]]:
    """(tool or None, args, observation) for each of its earlier replies that got an observation."""
    out: list[tuple[str | None, dict[str, Any], dict[str, Any]]] = []
    for reply, obs in itertools.pairwise(messages):
        if reply["role"] != "assistant" or obs["role"] != "user" or not obs["content"].startswith(_OBSERVATION):
            continue
        found = _ACTION.search(reply["content"])
        name, args = None, {}
        if found:
            name = found.group(1)
            try:
                args = json.loads(found.group(2) or "{}")
            except json.JSONDecodeError:
                name = None
        try:
            observation = json.loads(obs["content"][len(_OBSERVATION):])
        except json.JSONDecodeError:
            observation = {"ok": False}
        out.append((name, args, observation))
    return out


def _decide(settings: dict[str, Any], steps: list[tuple[str | None, dict[str, Any], dict[str, Any]]]) -> str:
    if steps and steps[-1][2].get("ok") is False:
        code = str((steps[-1][2].get("error") or {}).get("code", ""))
        if code in ABORT_CODES:  # the failures that end the task (the skill: Abort with the code)
            return _reply(f"The previous step failed with {code}; the skill cannot go on.",
                          f"Abort[{code}: {(steps[-1][2].get('error') or {}).get('message', '')}]")
    done = [(n, a, o) for n, a, o in steps if n is not None and o.get("ok") is True]
    if not done:
        return _call("query_parse", {})
    name, _, obs = done[-1]
    ladder = [float(t) for t in settings.get("threshold_ladder", [0.5, 0.4, 0.3, 0.2])]
    if name == "query_parse":
        return _call("read_image_files", {})
    if name == "read_image_files":
        return _call("object_filter", {"threshold": ladder[0]})
    if name == "object_filter":
        if obs.get("count", 0) > 0:
            return _call("vlm_filter", {"frames": "coarse"})
        lower = [t for t in ladder if t < float(obs.get("threshold", ladder[0]))]
        if lower:
            return _call("object_filter", {"threshold": lower[0]},
                         f"CRITICAL: 0 frames at threshold {obs.get('threshold')}. Dynamic Adjustment: I retry with "
                         f"{lower[0]} and keep it for every later step (Threshold Consistency).")
        return _reply("No frame holds the target even at the lowest threshold.",
                      "Abort[no_target_frames: the coarse filter found no frame at any threshold]")
    simple = {"vlm_filter": ("vlm_score", {"frames": "fine"}),
              "vlm_score": ("argmax_image_and_seg_id", {"frames": "ranked"}),
              "argmax_image_and_seg_id": ("segment_target_in_reference", {}),
              "expand_from_secondary_view": ("segment_all_target_object", {}),
              "segment_all_target_object": ("reconstruct_point_cloud", {"masks": "candidates"}),
              "centroid_complete": ("reconstruct_point_cloud", {"masks": "final"})}
    if name in simple:
        return _call(*simple[name])
    if name == "segment_target_in_reference" and settings.get("ste", True):
        return _call("vlm_frame_expansion", {})
    if name in ("segment_target_in_reference", "vlm_frame_expansion"):
        if settings.get("secondary_view", False):
            return _call("expand_from_secondary_view", {})
        return _call("segment_all_target_object", {})
    if name == "reconstruct_point_cloud":
        if obs.get("cloud") == "prelim" and settings.get("mge", True):
            return _call("centroid_complete", {"cloud": "prelim"})
        return _call("calculate_bbox", {"cloud": str(obs.get("cloud", "final"))})
    if name == "calculate_bbox":
        return _reply("The 3D bounding box has been calculated; the pipeline is complete.",
                      f"Finish[The 3D bounding box [cx, cy, cz, dx, dy, dz] is {obs.get('box')}.]")
    return _reply("I do not know this stage; the skill cannot go on.", f"Abort[aborted: unexpected tool {name}]")


def _call(tool: str, args: dict[str, Any], thought: str | None = None) -> str:
    return _reply(thought or _THOUGHTS[tool], f"{tool}({json.dumps(args)})")


def _reply(thought: str, action: str) -> str:
    return f"Thought: {thought}\nAction: {action}"


def _malformed(rng: random.Random) -> str:
    kind = rng.choice(("no_action", "bad_json", "unknown_tool"))
    if kind == "no_action":
        return "Thought: Let me think about the next step of the pipeline carefully."
    if kind == "bad_json":
        return "Thought: I call the next tool.\nAction: object_filter({threshold: 0.5,})"
    return "Thought: I will filter by mask.\nAction: filter_by_mask({\"threshold\": 0.5})"


__all__ = ["PolicySettings", "next_reply"]
