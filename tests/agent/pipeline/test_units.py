"""Unit tests of the pure parts: STE speculation equals the sequential rule, reply parsing, registry, policy."""

from __future__ import annotations

import asyncio
import itertools
import json
import random

import pytest

from tab_agent.pipeline.planners.react import skill_text
from tab_agent.pipeline.planners.react_reply import ReplyError, Terminal, ToolCall, parse_reply
from tab_agent.pipeline.planners.skill import SKILL, switches
from tab_agent.pipeline.registry import ToolUsageError
from tab_agent.pipeline.tools import default_registry
from tab_agent.pipeline.tools.temporal_expansion import START_WINDOW, expand_direction
from tab_schemas.agent import GroundOptions
from tab_sim.vlm.react_policy import PolicySettings, next_reply


def _world(seed: int) -> tuple[set[int], set[tuple[int, int]]]:
    rng = random.Random(seed)
    return {f for f in range(40) if rng.random() > 0.1}, {(f, n) for f in range(40) for n in range(40)
                                                          if rng.random() > 0.08}


@pytest.mark.parametrize("seed", range(25))
@pytest.mark.parametrize("window", [2, 3, 5])
async def test_speculative_windows_collect_what_the_sequential_rule_collects(seed: int, window: int) -> None:
    has_instance, yes = _world(seed)

    async def prepare(prev: int, span: list[int]) -> list[int]:
        out = []
        for f in span:
            if f not in has_instance:
                break
            out.append(f)
        return out

    async def verify(clip: list[int], cands: list[int]) -> list[bool]:
        return [(c, len(clip) + k) in yes for k, c in enumerate(cands)]

    ahead = list(range(1, 40))
    seq = await expand_direction(0, ahead, [0], budget=16, window=1, prepare=prepare, verify=verify)
    spec = await expand_direction(0, ahead, [0], budget=16, window=window, prepare=prepare, verify=verify)
    assert spec.accepted == seq.accepted
    assert spec.stop == seq.stop
    assert len(spec.accepted) <= 16
    assert spec.verified - seq.verified <= window - 1


@pytest.mark.parametrize("seed", range(25))
@pytest.mark.parametrize("window", [1, 2, 5])
async def test_preparing_ahead_collects_what_the_walk_collects_and_overlaps_verification(seed: int,
                                                                                          window: int) -> None:
    """`prepare_ahead` (ours) prepares the next window during the current verification: the same frames, the
    same stop, and the next window's preparation started before the verification answered whenever the walk
    went on; a preparation that the walk does not use is cancelled, never left running."""
    has_instance, yes = _world(seed)
    events: list[str] = []
    running: set[asyncio.Task[object]] = set()

    async def prepare(prev: int, span: list[int]) -> list[int]:
        events.append(f"prepare {span[0]}")
        task = asyncio.current_task()
        assert task is not None
        running.add(task)
        try:
            await asyncio.sleep(0)
            return list(itertools.takewhile(lambda f: f in has_instance, span))
        finally:
            running.discard(task)

    async def verify(clip: list[int], cands: list[int]) -> list[bool]:
        events.append(f"verify {cands[0]}")
        await asyncio.sleep(0.001)
        events.append(f"answered {cands[0]}")
        return [(c, len(clip) + k) in yes for k, c in enumerate(cands)]

    ahead = list(range(1, 40))
    plain = await expand_direction(0, ahead, [0], budget=16, window=window, prepare=prepare, verify=verify)
    events.clear()
    early = await expand_direction(0, ahead, [0], budget=16, window=window, prepare=prepare, verify=verify,
                                   prepare_ahead=True)
    assert (early.accepted, early.stop, early.verified) == (plain.accepted, plain.stop, plain.verified)
    assert not running  # nothing prepared ahead outlives the walk
    answered = [int(e.split()[1]) for e in events if e.startswith("answered")]
    for first in answered[:-1]:  # every window after which the walk went on had its successor under way
        nxt = next(int(e.split()[1]) for e in events if e.startswith("prepare") and int(e.split()[1]) > first)
        assert events.index(f"prepare {nxt}") < events.index(f"answered {first}")


async def test_a_direction_that_stops_at_once_wastes_at_most_the_first_window() -> None:
    async def prepare(prev: int, span: list[int]) -> list[int]:
        return list(span)

    async def verify(clip: list[int], cands: list[int]) -> list[bool]:
        return [False] * len(cands)

    out = await expand_direction(0, list(range(1, 40)), [0], budget=16, window=8, prepare=prepare, verify=verify)
    assert out.accepted == [] and out.stop == "vlm_no" and out.verified == START_WINDOW


async def test_a_verifier_may_stop_at_its_first_no() -> None:
    """Our schedule's verifier asks about a window's first frame alone and skips the rest on a NO: the walk stops
    there as it would with every answer, and counts only the verifications made."""
    async def prepare(prev: int, span: list[int]) -> list[int]:
        return list(span)

    async def verify(clip: list[int], cands: list[int]) -> list[bool]:
        return [True] * len(cands) if len(clip) < 3 else [False]

    out = await expand_direction(0, list(range(1, 40)), [0], budget=16, window=8, prepare=prepare, verify=verify)
    assert out.accepted == [1, 2] and out.stop == "vlm_no" and out.verified == 3

    async def short(clip: list[int], cands: list[int]) -> list[bool]:
        return [True]

    with pytest.raises(ValueError, match="only at a NO"):
        await expand_direction(0, list(range(1, 40)), [0], budget=16, window=8, prepare=prepare, verify=short)


async def test_expansion_never_collects_a_frame_twice() -> None:
    async def prepare(prev: int, span: list[int]) -> list[int]:
        return list(span)

    async def verify(clip: list[int], cands: list[int]) -> list[bool]:
        return [True] * len(cands)

    out = await expand_direction(10, [11, 12, 13, 14], [10], budget=8, window=3, prepare=prepare, verify=verify,
                                 collected=frozenset({13}))
    assert out.accepted == [11, 12] and out.stop == "already_collected"


def test_reply_parsing_turns_model_faults_into_errors() -> None:
    assert isinstance(parse_reply("Thought: hmm"), ReplyError)
    bad = parse_reply("Thought: x\nAction: object_filter({threshold: 0.5})")
    assert isinstance(bad, ReplyError) and bad.code == "invalid_json"
    call = parse_reply('Thought: go\nAction: object_filter({"threshold": 0.4})\nObservation: fake')
    assert isinstance(call, ToolCall) and call.name == "object_filter" and call.args == {"threshold": 0.4}
    fin = parse_reply("Thought: done\nAction: Finish[The box is [1, 2, 3, 4, 5, 6].]")
    assert isinstance(fin, Terminal) and fin.kind == "Finish"


def test_registry_lists_the_paper_tools_with_json_schemas_and_refuses_unknown_ones() -> None:
    reg = default_registry()
    assert reg.names[:3] == ["query_parse", "read_image_files", "object_filter"]
    assert "calculate_bbox" in reg.names and "centroid_complete" in reg.names
    described = json.loads(json.dumps(reg.describe()))
    assert all(d["parameters"]["type"] == "object" and d["description"] for d in described)
    with pytest.raises(ToolUsageError) as err:
        reg.get("filter_by_mask")
    assert err.value.code == "unknown_tool"
    with pytest.raises(ToolUsageError) as err:
        reg.get("object_filter").parse_args({"threshold": "high"})
    assert err.value.code == "invalid_arguments"


def test_policy_retries_lower_threshold_then_aborts() -> None:
    msgs = [{"role": "system", "content": "sys"},
            {"role": "user", "content": 'The query is: x\nSettings: {"ste": true, "mge": true, '
                                        '"secondary_view": false, "threshold_ladder": [0.5, 0.4]}'}]
    for action, obs in [("query_parse({})", {"ok": True}), ("read_image_files({})", {"ok": True, "count": 3}),
                        ('object_filter({"threshold": 0.5})', {"ok": True, "count": 0, "threshold": 0.5})]:
        msgs += [{"role": "assistant", "content": f"Thought: t\nAction: {action}"},
                 {"role": "user", "content": "Observation: " + json.dumps(obs)}]
    assert next_reply(msgs, None, PolicySettings()).endswith('object_filter({"threshold": 0.4})')
    msgs += [{"role": "assistant", "content": 'Thought: t\nAction: object_filter({"threshold": 0.4})'},
             {"role": "user", "content": "Observation: " + json.dumps({"ok": True, "count": 0, "threshold": 0.4})}]
    assert "Abort[no_target_frames" in next_reply(msgs, None, PolicySettings())


def test_the_skill_is_one_definition_that_the_registry_prompt_and_simulated_planner_follow() -> None:
    tools = list(dict.fromkeys(step.tool for step in SKILL))
    assert default_registry().names == tools
    text = skill_text()
    lines = [f"{step.number}. **{step.title}** ({step.call_text})" for step in SKILL]
    positions = [text.index(line) for line in lines]
    assert positions == sorted(positions)


@pytest.mark.parametrize(("ste", "mge", "secondary_view"), list(itertools.product([True, False], repeat=3)))
def test_the_simulated_react_planner_takes_the_skill_steps_in_order(ste: bool, mge: bool, secondary_view: bool) -> None:
    # The simulated VLM stands for an LLM that reads the skill: its tool calls must be SKILL's, step for step.
    options = GroundOptions(ste=ste, mge=mge, secondary_view=secondary_view)
    on = switches(options)
    expected = [step.tool for step in SKILL if step.switch is None or on[step.switch]]
    settings = json.dumps({**on, "threshold_ladder": [0.5]})
    msgs = [{"role": "system", "content": "sys"}, {"role": "user", "content": f"The query is: x\nSettings: {settings}"}]
    taken: list[str] = []
    clouds = iter(["prelim", "final"])
    for _ in range(len(expected) + 1):
        reply = next_reply(msgs, None, PolicySettings())
        action = parse_reply(reply)
        if isinstance(action, Terminal):
            assert action.kind == "Finish"
            break
        assert isinstance(action, ToolCall)
        taken.append(action.name)
        obs = {"ok": True, "count": 1, "threshold": 0.5, "box": [0, 0, 0, 1, 1, 1]}
        if action.name == "reconstruct_point_cloud":
            obs["cloud"] = next(clouds)
        msgs += [{"role": "assistant", "content": reply},
                 {"role": "user", "content": "Observation: " + json.dumps(obs)}]
    assert taken == expected


def test_unprobed_frames_next_to_a_kept_frame_are_mge_candidates() -> None:
    from tab_agent.pipeline.tools.filter import _between_kept

    frames = [0, 1, 2, 3, 4, 5, 6, 7, 8]
    probed = {0, 2, 4, 6, 8}
    assert _between_kept(frames, probed, kept={2}) == [1, 3]
    assert _between_kept(frames, probed, kept={8}) == [7]
    assert _between_kept(frames, probed, kept=set()) == []
