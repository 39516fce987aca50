"""The authors' schedule against ours on one query: every field of `Schedule` shows in the two call logs.

Both runs use the same tools, planner, options and services; only `GroundOptions.schedule` differs, so each
difference asserted here is one decision the `Schedule` object makes.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import pytest

from tab_agent.pipeline import PipelineFailure, run_grounding
from tab_agent.pipeline.endpoints import (
    GEOMETRY_CENTROID,
    GEOMETRY_RECONSTRUCT,
    VISION_ENCODE,
    VISION_SEGMENT,
    VISION_SEGMENT_POINTS,
    VLM_PARSE,
    VLM_SCENE_FILTER,
    VLM_SCORE,
    VLM_SELECT_MARK,
    VLM_VERIFY_TRACK,
)
from tab_agent.pipeline.schedule import AUTHORS, EARLY_FINE_STRIDE, MAX_VIEW_TRIES, OURS, SCHEDULES, Schedule
from tab_agent.pipeline.tools import reference_view, temporal_expansion
from tab_agent.pipeline.tools.frames import ENCODE_AHEAD_FRAMES
from tab_schemas.agent import GroundOptions, GroundRequest, GroundResult
from tab_schemas.groundtruth import ReferringQuery
from tests.agent.pipeline.stack import Clients, FakeContext, make_scene, service_stack

#: Small caps, so that the capped fields of our schedule visibly cap on a 30-frame scene.
OPTIONS = {"vlm_filter_max_frames": 4, "mge_max_frames": 3}
#: Perfect simulator profiles: the comparison is of call patterns, which model errors would only blur.
PERFECT = {"vision": {"oracle_profile": "perfect"}, "simvlm": {"profile": "perfect"}}


@dataclass
class Logged:
    result: GroundResult | None
    failure: PipelineFailure | None
    calls: list[tuple[str, dict[str, Any]]]
    peak: dict[str, int]

    def bodies(self, path: str) -> list[dict[str, Any]]:
        return [body for p, body in self.calls if p == path]


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ReferringQuery]:
    root = tmp_path_factory.mktemp("schedule_data")
    queries = make_scene(root, "synthS", seed=3, frames=30)
    return root, next(q for q in queries if q.unique)


async def _run(root: Path, query: str, schedule: str, job: str, options: dict[str, int] = OPTIONS) -> Logged:
    async with service_stack(root, **PERFECT) as clients:
        ctx = FakeContext(job_id=job, data_root=root, clients=clients)
        request = GroundRequest(scene_id="synthS", query=query, options=GroundOptions(schedule=schedule, **options))
        result, failure = None, None
        try:
            result = await run_grounding(request, ctx)
        except PipelineFailure as exc:
            failure = exc
        return Logged(result, failure, _log(clients), _peak(clients))


def _log(clients: Clients) -> list[tuple[str, dict[str, Any]]]:
    return [*clients.vision.log, *clients.geometry.log, *clients.vlm.log]


def _peak(clients: Clients) -> dict[str, int]:
    return {**clients.vision.peak, **clients.geometry.peak, **clients.vlm.peak}


@pytest.fixture(scope="module")
def runs(scene: tuple[Path, ReferringQuery]) -> dict[str, Logged]:
    import asyncio

    root, q = scene
    return {name: asyncio.run(_run(root, q.description, name, f"sched_{name}")) for name in ("ours", "authors")}


def _frames(body: dict[str, Any]) -> list[int]:
    return [f["frame"] if isinstance(f, dict) else f for f in body["frames"]]


def test_both_schedules_find_the_target(runs: dict[str, Logged]) -> None:
    assert runs["ours"].result is not None and runs["authors"].result is not None


def test_frames_per_request_and_concurrency(runs: dict[str, Logged]) -> None:
    ours, authors = runs["ours"], runs["authors"]
    for path in (VISION_SEGMENT, VLM_SCENE_FILTER, VLM_SCORE):
        assert all(len(_frames(b)) == 1 for b in authors.bodies(path)), path
    assert len(ours.bodies(VISION_SEGMENT)[0]["frames"]) > 1
    assert len(ours.bodies(VLM_SCENE_FILTER)) == 1 and len(_frames(ours.bodies(VLM_SCENE_FILTER)[0])) > 1
    assert len(ours.bodies(VLM_SCORE)) == 1
    # one request in flight at a time in the authors' schedule, on every endpoint
    assert max(authors.peak.values()) == 1


def test_cache_and_coarse_presence(runs: dict[str, Logged]) -> None:
    ours, authors = runs["ours"], runs["authors"]
    assert all(b["use_cache"] for b in ours.bodies(VISION_SEGMENT))
    assert not any(b["use_cache"] for b in authors.bodies(VISION_SEGMENT))
    assert not any(b["presence_only"] for b in ours.bodies(VISION_SEGMENT))
    n = len(ours.bodies(VISION_SEGMENT)[0]["frames"])
    assert [b["presence_only"] for b in authors.bodies(VISION_SEGMENT)][:n] == [True] * n
    full = Counter(f for b in ours.bodies(VISION_SEGMENT) for f in _frames(b))
    assert max(full.values()) == 1  # ours: each frame segmented once per job
    again = Counter(f for b in authors.bodies(VISION_SEGMENT) if not b["presence_only"] for f in _frames(b))
    assert max(again.values()) > 1  # the authors': the same frame segmented again at a later step


def test_ste_window_and_geometric_association(runs: dict[str, Logged]) -> None:
    ours, authors = runs["ours"], runs["authors"]
    # ours verifies a window of frames per step (against one clip, see test_ste_shared_window_clip); the authors
    # one frame at a time
    windows = Counter(tuple(c["frame"] for c in b["reference_clip"]) for b in ours.bodies(VLM_VERIFY_TRACK))
    assert max(windows.values()) > 1 and authors.peak.get(VLM_VERIFY_TRACK, 0) == 1
    # the authors ask the VLM for a mark id in every STE frame before verifying it; ours associate by overlap
    verified = [b["candidate"]["frame"] for b in authors.bodies(VLM_VERIFY_TRACK)]
    picked = {b["image"]["frame"] for b in authors.bodies(VLM_SELECT_MARK)}
    assert verified and set(verified) <= picked
    assert len(ours.bodies(VLM_SELECT_MARK)) < len(verified)


def test_single_candidate_shortcut(runs: dict[str, Logged]) -> None:
    ours, authors = runs["ours"], runs["authors"]
    # a unique-class query: ours never asks for the id of a lone candidate, the authors always do
    single = [b for b in authors.bodies(VLM_SELECT_MARK) if len(b["marks"]) == 1]
    assert single and not [b for b in ours.bodies(VLM_SELECT_MARK) if len(b["marks"]) == 1]


async def test_ste_directions(scene: tuple[Path, ReferringQuery], monkeypatch: pytest.MonkeyPatch) -> None:
    """The authors walk backward after forward, with the forward frames in the backward clip; ours walks both at
    once, each clip holding the reference view alone to start with."""
    walks: dict[str, list[list[int]]] = {"ours": [], "authors": []}
    original = temporal_expansion.expand_direction

    async def recorded(start: Any, ahead: Any, clip: list[Any], **kw: Any) -> Any:
        walks[current].append([t.frame for t in clip])
        return await original(start, ahead, clip, **kw)

    monkeypatch.setattr(temporal_expansion, "expand_direction", recorded)
    root, q = scene
    for current in ("ours", "authors"):
        logged = await _run(root, q.description, current, f"walks_{current}")
        assert logged.result is not None and logged.result.reference_frame is not None
        ref = logged.result.reference_frame
        forward, backward = walks[current][:2]  # the main expansion's two directions, in the order started
        assert forward == [ref], current
        if current == "ours":
            assert backward == [ref]
        else:
            assert backward[0] == ref and len(backward) > 1  # the forward frames ride along


async def test_ste_prepare_ahead(scene: tuple[Path, ReferringQuery], monkeypatch: pytest.MonkeyPatch) -> None:
    """Ours prepares the next STE window (segments, mark choices, target images) while the VLM verifies the
    current one; the authors prepare a frame only after the previous frame's answer."""
    walks: dict[str, list[list[str]]] = {"ours": [], "authors": []}  # one event log per direction walked
    original = temporal_expansion.expand_direction

    async def recorded(start: Any, ahead: Any, clip: list[Any], *, prepare: Any, verify: Any, **kw: Any) -> Any:
        log: list[str] = []
        walks[current].append(log)

        async def logged_prepare(previous: Any, span: Any) -> Any:
            log.append("prepare")
            return await prepare(previous, span)

        async def logged_verify(shown: Any, candidates: Any) -> Any:
            log.append("verify")
            answers = await verify(shown, candidates)
            log.append("answered")
            return answers

        return await original(start, ahead, clip, prepare=logged_prepare, verify=logged_verify, **kw)

    monkeypatch.setattr(temporal_expansion, "expand_direction", recorded)
    root, _ = scene
    queries = [ReferringQuery.model_validate(q)
               for q in json.loads((root / "scenes" / "synthS" / "gt" / "queries.json").read_text())]
    for i, q in enumerate(queries):  # the first query whose expansion goes past its first window in our walk
        current = "ours"
        walks["ours"].clear()
        logged = await _run(root, q.description, current, f"ahead_ours_{i}")
        if any(log.count("answered") > 1 for log in walks["ours"]):
            break
    current = "authors"
    logged = await _run(root, q.description, current, "ahead_authors")
    assert logged.result is not None and logged.result.reference_frame is not None

    def overlapped(name: str) -> int:
        """Preparations that started while the same walk's verification was waiting for its answer."""
        count = 0
        for log in walks[name]:
            waiting = 0
            for event in log:
                waiting += {"verify": 1, "answered": -1}.get(event, 0)
                count += event == "prepare" and waiting > 0
        return count

    assert overlapped("ours") > 0
    assert overlapped("authors") == 0 and sum(log.count("prepare") for log in walks["authors"]) > 1


def test_ste_shared_window_clip(runs: dict[str, Logged]) -> None:
    """Ours shows every frame of a speculative window the same clip (one shared prompt prefix); the authors'
    sequential walk shows each frame a clip one frame longer than the last."""
    def clips(run: Logged) -> Counter[tuple[int, ...]]:
        return Counter(tuple(c["frame"] for c in b["reference_clip"]) for b in run.bodies(VLM_VERIFY_TRACK))

    assert max(clips(runs["ours"]).values()) > 1
    assert max(clips(runs["authors"]).values()) == 1


async def test_defer_doubtful_lone_candidate(scene: tuple[Path, ReferringQuery],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """With every lone candidate doubtful (a bar above any score), ours tries the other ranked views first and
    takes a deferred one last (recorded); the authors take the first ranked view with an id."""
    monkeypatch.setattr(reference_view, "LONE_CANDIDATE_MIN_SCORE", 1.01)
    root, q = scene
    ours = await _run(root, q.description, "ours", "lone_ours")
    authors = await _run(root, q.description, "authors", "lone_authors")
    assert ours.result is not None and authors.result is not None
    assert any(f.startswith("lone_doubtful_candidate_used:") for f in ours.result.fallbacks)
    assert not any(f.startswith("lone_doubtful_candidate_used:") for f in authors.result.fallbacks)


def test_fine_filter_cap(runs: dict[str, Logged]) -> None:
    ours, authors = runs["ours"], runs["authors"]
    judged_ours = sum(len(_frames(b)) for b in ours.bodies(VLM_SCENE_FILTER))
    judged_authors = sum(len(_frames(b)) for b in authors.bodies(VLM_SCENE_FILTER))
    assert judged_ours == OPTIONS["vlm_filter_max_frames"] < judged_authors


def test_off_target_check(runs: dict[str, Logged]) -> None:
    def reference_clouds(run: Logged) -> int:
        return sum(b["out"].endswith("/reference.ply") for b in run.bodies(GEOMETRY_RECONSTRUCT))

    assert reference_clouds(runs["ours"]) == 1 and reference_clouds(runs["authors"]) == 0


def test_reidentify_collected(runs: dict[str, Logged]) -> None:
    authors, ours = runs["authors"], runs["ours"]
    assert authors.result is not None
    calls = authors.calls
    last_verify = max(i for i, (p, _) in enumerate(calls) if p == VLM_VERIFY_TRACK)
    after = {b["image"]["frame"] for p, b in calls[last_verify:] if p == VLM_SELECT_MARK}
    assert set(authors.result.ste_frames) <= after
    ours_calls = ours.calls
    ours_last = max(i for i, (p, _) in enumerate(ours_calls) if p == VLM_VERIFY_TRACK)
    assert not [p for p, _ in ours_calls[ours_last:] if p == VLM_SELECT_MARK]


def test_mge_cap_and_point_prompts(runs: dict[str, Logged]) -> None:
    ours, authors = runs["ours"], runs["authors"]
    mge = [b for b in ours.bodies(GEOMETRY_CENTROID) if b["cloud"].endswith("/prelim.ply")]
    mge_authors = [b for b in authors.bodies(GEOMETRY_CENTROID) if b["cloud"].endswith("/prelim.ply")]
    assert mge[0]["options"]["max_frames"] == OPTIONS["mge_max_frames"]  # the visibility call (then mask support)
    assert mge_authors[0]["options"]["max_frames"] == len(mge_authors[0]["frames"]) > OPTIONS["mge_max_frames"]
    assert len(ours.bodies(VISION_SEGMENT_POINTS)) == 1 and not authors.bodies(VISION_SEGMENT_POINTS)


async def test_view_tries(scene: tuple[Path, ReferringQuery], monkeypatch: pytest.MonkeyPatch) -> None:
    async def no_id(run: Any, frame: int, found: Any) -> tuple[str, None]:
        return "", None

    monkeypatch.setattr(reference_view, "mark_target", no_id)
    root, q = scene
    ours = await _run(root, q.description, "ours", "views_ours", {})
    authors = await _run(root, q.description, "authors", "views_authors", {})
    assert ours.failure is not None and authors.failure is not None
    tried_ours, tried_authors = ours.failure.details["tried"], authors.failure.details["tried"]
    ranked = len(_frames(authors.bodies(VLM_SCORE)[0])) * len(authors.bodies(VLM_SCORE))
    assert len(tried_ours) == MAX_VIEW_TRIES < len(tried_authors) == ranked


def test_prompt_layout(runs: dict[str, Logged]) -> None:
    ours, authors = runs["ours"], runs["authors"]
    for path in (VLM_SCENE_FILTER, VLM_SCORE):
        assert {b["layout"] for b in ours.bodies(path)} == {"shared_prefix"}, path
        assert {b["layout"] for b in authors.bodies(path)} == {"per_tool"}, path


async def test_coarse_probe(scene: tuple[Path, ReferringQuery], runs: dict[str, Logged],
                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Ours segments at most `coarse_probe_frames` evenly spaced frames in the coarse filter (the scene's 30
    frames here, under the default of 150; 10 with a smaller probe) and the frames in between later, on demand;
    the authors' coarse filter segments every frame."""
    root, q = scene
    first_ours = sorted(f for b in runs["ours"].bodies(VISION_SEGMENT)[:2] for f in _frames(b))  # two parts
    assert len(first_ours) == 30 and OURS.coarse_probe_frames is not None and OURS.coarse_probe_frames > 30
    authors_coarse = [f for b in runs["authors"].bodies(VISION_SEGMENT) if b["presence_only"] for f in _frames(b)]
    assert sorted(set(authors_coarse)) == first_ours
    monkeypatch.setitem(SCHEDULES, "ours", replace(OURS, coarse_probe_frames=10))
    probed = await _run(root, q.description, "ours", "probe_ours")
    bodies = probed.bodies(VISION_SEGMENT)
    coarse = {f for b in bodies[:2] for f in _frames(b)}
    assert probed.result is not None and len(coarse) == 10
    later = {f for b in bodies[2:] for f in _frames(b)}
    assert later and not later & coarse  # in-between frames, each segmented once


async def _in_flight_when_sent(scene: tuple[Path, ReferringQuery], job: str, sent: tuple[str, str],
                               watched: tuple[str, str]) -> list[int]:
    """Run ours once; each time the job sends `sent` (service, path), how many `watched` requests are in flight."""
    root, q = scene
    seen: list[int] = []
    async with service_stack(root, **PERFECT) as clients:
        client, other = getattr(clients, sent[0]), getattr(clients, watched[0])
        call = client.call

        async def spy(path: str, body: Any, response: Any, **kw: Any) -> Any:
            if path == sent[1]:
                seen.append(other.in_flight(watched[1]))
            return await call(path, body, response, **kw)

        client.call = spy
        ctx = FakeContext(job_id=job, data_root=root, clients=clients)
        await run_grounding(GroundRequest(scene_id="synthS", query=q.description,
                                          options=GroundOptions(**OPTIONS)), ctx)
    return seen


async def test_early_fine_filter(scene: tuple[Path, ReferringQuery], runs: dict[str, Logged]) -> None:
    """Ours segments every other probed frame first and judges that part's picks on the VLM while the segmenter
    works on the rest; the authors judge only after the whole coarse filter, picks from all of it."""
    ours, authors = runs["ours"], runs["authors"]
    parts = [_frames(b) for b in ours.bodies(VISION_SEGMENT)[:2]]
    probe = sorted(parts[0] + parts[1])
    assert EARLY_FINE_STRIDE == 2 and parts == [probe[::2], probe[1::2]]
    judged = {f for b in ours.bodies(VLM_SCENE_FILTER) for f in _frames(b)}
    assert judged and judged <= set(parts[0])  # the first part holds more target frames than the cap (4) here
    assert {f for b in authors.bodies(VLM_SCENE_FILTER) for f in _frames(b)} - set(probe[::2])
    segmenting = await _in_flight_when_sent(scene, "early_overlap", ("vlm", VLM_SCENE_FILTER),
                                            ("vision", VISION_SEGMENT))
    assert segmenting and segmenting[0] == 1  # the rest was being segmented when the judging started


async def test_encode_ahead(scene: tuple[Path, ReferringQuery], runs: dict[str, Logged],
                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Ours has the segmenter encode the coarse filter's first frames (a batch per request, in that request's
    order) while the VLM parses the query, and the unprobed frames next to the coarse ones (nearest to the fine
    filter's picks first) while the VLM judges; the authors' segmenter waits for the prompts."""
    ours, authors = runs["ours"], runs["authors"]
    vision = [(p, b) for p, b in ours.calls if p in (VISION_ENCODE, VISION_SEGMENT)]
    coarse_at = next(i for i, (p, _) in enumerate(vision) if p == VISION_SEGMENT)
    during_parse = [_frames(b) for p, b in vision[:coarse_at]]
    flat = [f for b in during_parse for f in b]
    assert during_parse and all(len(b) <= ENCODE_AHEAD_FRAMES for b in during_parse)
    assert flat == _frames(vision[coarse_at][1])[: len(flat)]
    assert not authors.bodies(VISION_ENCODE)
    parsing = await _in_flight_when_sent(scene, "encode_overlap", ("vision", VISION_ENCODE), ("vlm", VLM_PARSE))
    assert parsing and parsing[0] == 1  # the first batch went while the parse was in flight
    root, q = scene
    monkeypatch.setitem(SCHEDULES, "ours", replace(OURS, coarse_probe_frames=10))
    probed = await _run(root, q.description, "ours", "encode_unprobed")
    coarse = {f for b in probed.bodies(VISION_SEGMENT)[:2] for f in _frames(b)}
    picks = {f for b in probed.bodies(VLM_SCENE_FILTER) for f in _frames(b)}
    unprobed = [f for b in probed.bodies(VISION_ENCODE) for f in _frames(b) if f not in coarse]
    assert probed.result is not None and unprobed and picks
    assert unprobed == sorted(unprobed, key=lambda f: (min(abs(f - p) for p in picks), f))  # scene frames 0..29


def test_every_schedule_field_is_exercised() -> None:
    # a new field of Schedule needs its own comparison above; this list is the check that it got one
    covered = {"name", "frames_per_request", "cache", "coarse_presence_only", "ste_window", "geometric_association",
               "single_candidate_shortcut", "defer_doubtful_lone_candidate", "ste_directions_concurrent",
               "ste_shared_window_clip", "ste_prepare_ahead", "view_tries", "fine_filter_capped", "off_target_check",
               "reidentify_collected",
               "mge_capped_point_prompts", "shared_prompt_prefix", "early_fine_filter", "coarse_probe_frames",
               "encode_ahead"}
    assert {f.name for f in fields(Schedule)} == covered
    assert all(getattr(OURS, f) != getattr(AUTHORS, f) for f in covered)
