"""The pipeline over the real services (oracle vision, geometry, vlm-proxy -> simulated VLM), in process."""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from tab_agent.pipeline import JobCancelled, PipelineFailure, run_grounding
from tab_agent.pipeline.grounding import new_run
from tab_agent.pipeline.planners.skill import SKILL
from tab_agent.pipeline.schedule import MAX_VIEW_TRIES, STE_WINDOW
from tab_agent.pipeline.state import Track
from tab_agent.pipeline.tools import reference_view
from tab_agent.pipeline.tools.geometric_expansion import MGE_MAX_POINT_PROMPTS
from tab_agent.pipeline.tools.temporal_expansion import _off_target
from tab_scenes.boxes import iou_xyxy
from tab_scenes.groundtruth import load_ground_truth, load_instance_mask
from tab_scenes.store import load_scene
from tab_schemas.agent import GroundOptions, GroundRequest, GroundResult
from tab_schemas.groundtruth import GroundTruth, ReferringQuery
from tab_schemas.vision import FrameInstances
from tests.agent.pipeline.stack import FakeContext, iou, make_scene, service_stack


@dataclass
class Scenes:
    root: Path
    queries: dict[str, list[ReferringQuery]]

    def gt(self, scene_id: str) -> GroundTruth:
        return GroundTruth.model_validate_json((self.root / "scenes" / scene_id / "gt" / "objects.json").read_text())


@pytest.fixture(scope="session")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> Scenes:
    root = tmp_path_factory.mktemp("pipeline_data")
    queries = {sid: make_scene(root, sid, seed=seed, frames=30) for sid, seed in (("synthA", 3), ("synthB", 11))}
    return Scenes(root, queries)


async def _ground(clients: object, root: Path, scene: str, query: str, job: str, **opts: object) -> GroundResult:
    ctx = FakeContext(job_id=job, data_root=root, clients=clients)
    return await run_grounding(GroundRequest(scene_id=scene, query=query, options=GroundOptions(**opts)), ctx)


def _iou(scenes: Scenes, scene: str, q: ReferringQuery, r: GroundResult) -> float:
    obj = next(o for o in scenes.gt(scene).objects if o.id == q.object_id)
    return iou(r.aabb, obj.center, obj.size)


#: Floor of the clean-scene grounding test under the realistic simulators. Measured 36/40 (0.90, mean IoU 0.81) when
#: the honest simulators landed; the runs are seeded, so the margin is not for noise: it lets a change of the method
#: trade up to six of these queries for gains elsewhere (make ablation) before this test calls it a regression, and
#: six is three binomial standard deviations of 40 queries at 0.9.
CLEAN_FLOOR = 30 / 40


@pytest.mark.slow
async def test_skill_planner_grounds_most_queries_and_react_gives_the_same_boxes(scenes: Scenes) -> None:
    jobs = [(sid, q) for sid, qs in scenes.queries.items() for q in qs][:40]
    assert len(jobs) >= 30 and any(q.unique for _, q in jobs) and any(not q.unique for _, q in jobs)
    async with service_stack(scenes.root) as clients:
        results = [await _ground(clients, scenes.root, sid, q.description, f"s{i}") for i, (sid, q) in enumerate(jobs)]
        ious = [_iou(scenes, sid, q, r) for (sid, q), r in zip(jobs, results, strict=True)]
        hits = [x >= 0.5 for x in ious]
        print(f"skill planner: {sum(hits)}/{len(jobs)} at IoU >= 0.5, mean IoU {sum(ious) / len(ious):.3f}")
        assert sum(hits) >= CLEAN_FLOOR * len(jobs)
        # every 4th job (10, both scenes, unique and multiple); all 40 agree when run (see the pipeline's report)
        for i, ((sid, q), skill) in list(enumerate(zip(jobs, results, strict=True)))[::4]:
            react = await _ground(clients, scenes.root, sid, q.description, f"r{i}", planner="react")
            assert react.aabb == skill.aabb
            assert react.stages_run == skill.stages_run
    for r in results:
        assert r.accounting.vlm.model_calls <= 80


async def test_react_survives_malformed_replies(scenes: Scenes, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TAB_SIMVLM_PLANNER_ERROR_RATE", "0.25")
    q = scenes.queries["synthA"][0]
    async with service_stack(scenes.root) as clients:
        skill = await _ground(clients, scenes.root, "synthA", q.description, "sk")
        react = await _ground(clients, scenes.root, "synthA", q.description, "rk", planner="react", max_steps=30)
    trace = json.loads((scenes.root / "jobs" / "rk" / "trace.json").read_text())
    assert any(s["tool"] is None and s["error"] for s in trace["steps"])
    assert react.aabb == skill.aabb


ABLATIONS = {
    "a": ({"ste": False, "mge": False}, {"vlm_frame_expansion": False, "centroid_complete": False}),
    "b": ({"ste": False, "mge": True}, {"vlm_frame_expansion": False, "centroid_complete": True}),
    "c": ({"ste": True, "mge": False}, {"vlm_frame_expansion": True, "centroid_complete": False}),
    "d": ({}, {"vlm_frame_expansion": True, "centroid_complete": True}),
}


def _noisy_settings() -> tuple[dict[str, str], dict[str, str]]:
    """`make ablation`'s simulators (tab_eval.ablation.SIMULATOR_ENV) as vision and simulated-VLM settings."""
    from tab_eval.ablation import SIMULATOR_ENV as ENV

    vision = {k.removeprefix("TAB_VISION_").lower(): v for k, v in ENV.items() if k.startswith("TAB_VISION_")}
    simvlm = {k.removeprefix("TAB_SIMVLM_").lower(): v for k, v in ENV.items() if k.startswith("TAB_SIMVLM_")}
    return vision, simvlm


async def test_ablation_switches_change_exactly_the_expansion_stages(scenes: Scenes) -> None:
    """Each row of `make ablation` runs the skill with only its expansion stages switched, on noisy data.

    Which row is best is not asserted here: ten queries cannot tell rows apart (measured with the honest
    simulators: mean IoU none 0.876, MGE only 0.922, STE only 0.894, full 0.908, and the full row's edge over MGE
    alone is a handful of queries in 120). That claim is `make ablation`'s, with paired intervals, and
    tests/eval/test_report_tables.py holds the README's wording to the committed report.
    """
    # As `make ablation`: a 60-frame scene (30 are too sparse for temporal expansion to find adjacent views) and
    # its imperfect simulators (missed instances, spill, false positives, wrong VLM answers).
    qs = make_scene(scenes.root, "synthN", seed=11, frames=60, noisy=True)[:10]
    vision, simvlm = _noisy_settings()
    means: dict[str, float] = {}
    base = {step.tool for step in SKILL if step.switch is None}
    async with service_stack(scenes.root, vision=vision, simvlm=simvlm) as clients:
        for row, (opts, expect) in ABLATIONS.items():
            ious = []
            for i, q in enumerate(qs):
                try:
                    r = await _ground(clients, scenes.root, "synthN", q.description, f"ab{row}{i}", **opts)
                except PipelineFailure:
                    ious.append(0.0)
                    continue
                for stage, present in expect.items():
                    assert (stage in r.stages_run) is present
                assert set(r.stages_run) - set(expect) == base
                if row == "a":
                    assert r.ste_frames == [r.reference_frame] and r.mge_frames == []
                if row == "b":
                    assert r.ste_frames == [r.reference_frame]
                if row == "c":
                    assert r.mge_frames == []
                ious.append(_iou(scenes, "synthN", q, r))
            means[row] = sum(ious) / len(ious)
    print("ablation mean IoU:", {k: round(v, 4) for k, v in means.items()})
    # most of these queries are grounded in every row (the expansions refine a box, they do not find the target)
    assert all(m > 0.5 for m in means.values()), means


async def test_threshold_is_lowered_and_kept(scenes: Scenes) -> None:
    q = scenes.queries["synthA"][0]
    async with service_stack(scenes.root, vision={"oracle_profile": "perfect", "oracle_score": 0.35}) as clients:
        r = await _ground(clients, scenes.root, "synthA", q.description, "thr")
    assert r.threshold_used == 0.3
    assert r.fallbacks[:2] == ["coarse_threshold_lowered:0.5->0.4", "coarse_threshold_lowered:0.4->0.3"]
    trace = json.loads((scenes.root / "jobs" / "thr" / "trace.json").read_text())
    assert [s["args"].get("threshold") for s in trace["steps"] if s["tool"] == "object_filter"] == [0.5, 0.4, 0.3]


async def test_no_target_anywhere_fails_with_a_reason_code(scenes: Scenes) -> None:
    async with service_stack(scenes.root, vision={"oracle_profile": "perfect", "oracle_score": 0.1}) as clients:
        with pytest.raises(PipelineFailure) as err:
            await _ground(clients, scenes.root, "synthA", scenes.queries["synthA"][0].description, "none")
    assert err.value.code == "no_target_frames"


async def test_fine_filter_removing_every_frame_falls_back_to_the_coarse_frames(scenes: Scenes) -> None:
    # A unique target without anchors is visible in every coarse frame, so flipping every yes/no answer turns the
    # whole fine filter to NO (frames without the target would turn to YES and hide the fallback).
    # Both simulators perfect: a realistic segmenter's false positives would add coarse frames without the target.
    q = next(q for q in scenes.queries["synthA"] if q.unique and not q.anchor_ids)
    async with service_stack(scenes.root, vision={"oracle_profile": "perfect"},
                             simvlm={"profile": "perfect", "wrong_yes_no_rate": 1.0}) as clients:
        r = await _ground(clients, scenes.root, "synthA", q.description, "fine0")
    assert "fine_filter_empty:reverted_to_coarse" in r.fallbacks
    trace = json.loads((scenes.root / "jobs" / "fine0" / "trace.json").read_text())
    fine = next(s for s in trace["steps"] if s["tool"] == "vlm_filter")
    coarse = next(s for s in trace["steps"] if s["tool"] == "object_filter")
    assert fine["fallbacks"] == ["fine_filter_empty:reverted_to_coarse"]
    assert fine["observation"]["count"] == min(coarse["observation"]["count"], 20)


async def test_no_id_in_the_ranked_views_tries_the_next_ones_then_fails_with_a_code(scenes: Scenes) -> None:
    # The scene's chairs are red, green, blue and brown. Asked for "the purple chair", the simulated VLM finds no
    # mark that fits in any ranked view and answers -1 ('none of the marks') each time: the tool moves on to the
    # next ranked view, MAX_VIEW_TRIES times, then fails with a reason code.
    colours = {o.attributes.get("color") for o in scenes.gt("synthA").objects if o.label == "chair"}
    assert "purple" not in colours and len(colours) >= 2
    async with service_stack(scenes.root, vision={"oracle_profile": "perfect"}) as clients:
        with pytest.raises(PipelineFailure) as err:
            await _ground(clients, scenes.root, "synthA", "The purple chair.", "noid")
    assert err.value.code == "no_reference_view"
    trace = json.loads((scenes.root / "jobs" / "noid" / "trace.json").read_text())
    step = next(s for s in trace["steps"] if s["tool"] == "argmax_image_and_seg_id")
    tried = err.value.details["tried"]
    assert len(tried) == MAX_VIEW_TRIES and step["fallbacks"] == [f"no_id_in_view:{f}" for f in tried]


async def test_cross_view_check_outvotes_a_wrong_mark_and_keeps_an_agreed_one(
    scenes: Scenes, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`cross_view_check` names the target in the next two ranked views. With a wrong mark forced in the reference
    view (another chair), the two other views agree on the target and the check takes it: a miss becomes a hit.
    With every mark right, the views agree and nothing changes but the extra calls."""
    qs = [(sid, q) for sid in ("synthA", "synthB") for q in scenes.queries[sid] if not q.unique]
    sid, q = qs[0]
    wrong_once: dict[str, bool] = {}
    real = reference_view.select_mark

    async def first_choice_wrong(run: object, frame: int, image: str, found: FrameInstances) -> int | None:
        mark = await real(run, frame, image, found)  # type: ignore[arg-type]
        job = run.job_dir_ref  # type: ignore[attr-defined]
        if mark is not None and len(found.instances) > 1 and not wrong_once.get(job):
            wrong_once[job] = True
            return next(i.id for i in found.instances if i.id != mark)
        return mark

    perfect = {"vision": {"oracle_profile": "perfect"}, "simvlm": {"profile": "perfect"}}
    async with service_stack(scenes.root, **perfect) as clients:
        plain = await _ground(clients, scenes.root, sid, q.description, "cv_plain", cross_view_check=True)
        assert not any(f.startswith("cross_view_check:") for f in plain.fallbacks)
        off = await _ground(clients, scenes.root, sid, q.description, "cv_off")
        assert plain.aabb == off.aabb and plain.reference_frame == off.reference_frame
        checks = [b for p, b in clients.geometry.log if "/views/check_" in b.get("out", "")]
        assert len(checks) == 3  # the reference view's target and the two other views', one cloud each
        monkeypatch.setattr(reference_view, "select_mark", first_choice_wrong)
        wrong = await _ground(clients, scenes.root, sid, q.description, "cv_wrong")
        fixed = await _ground(clients, scenes.root, sid, q.description, "cv_fixed", cross_view_check=True)
    assert _iou(scenes, sid, q, wrong) < 0.5 <= _iou(scenes, sid, q, fixed)
    assert any(f.startswith(f"cross_view_check:{wrong.reference_frame}->") for f in fixed.fallbacks)
    assert fixed.reference_frame != wrong.reference_frame


async def test_mge_finding_nothing_falls_back_to_ste_frames(scenes: Scenes) -> None:
    q = scenes.queries["synthA"][0]
    async with service_stack(scenes.root) as clients:
        r = await _ground(clients, scenes.root, "synthA", q.description, "mge0", mge_max_frames=0)
    assert "mge_found_nothing:using_ste_frames" in r.fallbacks and r.mge_frames == []


async def test_result_artifacts_and_accounting(scenes: Scenes) -> None:
    q = scenes.queries["synthA"][0]
    async with service_stack(scenes.root) as clients:
        r = await _ground(clients, scenes.root, "synthA", q.description, "art")
    for key in ("trace", "result", "target_ply", "reference_view", "box_views", "masks"):
        assert (scenes.root / r.artifacts[key]).is_file(), key
    acc = r.accounting
    assert acc.vlm.model_calls == sum(v for k, v in acc.by_kind.items() if k.startswith("vlm."))
    assert 5 <= acc.critical_path_rounds < acc.vlm.model_calls
    assert set(r.timings) >= {"coarse_filter", "ste", "mge", "reconstruct"}


async def test_call_budget_rules_hold_and_the_authors_schedule_is_sequential(scenes: Scenes) -> None:
    # The rules behind our 300-frame budget (docs/reference-code.md#our-budget: <= 80 VLM calls, <= 330 segmented
    # frame-prompt pairs; the bench reports the measured worst job): each frame text-segmented once per prompt, at
    # most MGE_MAX_POINT_PROMPTS point-prompted frames, a capped fine filter, STE verifications within budget +
    # windows.
    q = next(q for q in scenes.queries["synthA"] if not q.unique)
    n = len(load_scene(scenes.root, "synthA").frames)
    async with service_stack(scenes.root) as clients:
        ours = await _ground(clients, scenes.root, "synthA", q.description, "budget")
        ref = await _ground(clients, scenes.root, "synthA", q.description, "budget_ref", schedule="authors")
    acc, opts = ours.accounting, GroundOptions()
    assert acc.vision.frames <= n + MGE_MAX_POINT_PROMPTS
    assert acc.by_kind.get("vision.segment-points", 0) <= 1
    assert acc.by_kind["vlm.scene-filter"] <= opts.vlm_filter_max_frames
    assert acc.by_kind["vlm.score"] <= acc.by_kind["vlm.scene-filter"]
    assert acc.by_kind.get("vlm.verify-track", 0) <= opts.ste_max_frames + 2 * (STE_WINDOW - 1)
    # authors: no cache, batch 1, nothing concurrent: one sequential round per model call, and more work
    racc = ref.accounting
    assert racc.vision.cache_hits == 0
    assert racc.critical_path_rounds == racc.vlm.model_calls + racc.vision.frames
    assert racc.vision.frames > acc.vision.frames - acc.vision.cache_hits
    assert racc.critical_path_rounds > 3 * acc.critical_path_rounds
    assert _iou(scenes, "synthA", q, ref) >= 0.5 and _iou(scenes, "synthA", q, ours) >= 0.5


async def test_cancel_stops_model_calls(scenes: Scenes) -> None:
    q = scenes.queries["synthA"][0]
    async with service_stack(scenes.root) as clients:
        ctx = FakeContext(job_id="cancel", data_root=scenes.root, clients=clients)
        task = asyncio.create_task(run_grounding(GroundRequest(scene_id="synthA", query=q.description), ctx))
        while not any(e.get("stage") == "fine_filter" for e in ctx.events):
            await asyncio.sleep(0.01)
        ctx.cancelled = True
        calls_at_cancel = sum(clients.vlm.calls.values()) + sum(clients.vision.calls.values())
        with pytest.raises(JobCancelled):
            await asyncio.wait_for(task, 5)
    assert sum(clients.vlm.calls.values()) + sum(clients.vision.calls.values()) <= calls_at_cancel + 1


def _track(root: Path, job: str, frame: int, inst: np.ndarray, oid: int) -> Track:
    """A track of object `oid` in `frame` from the ground-truth instance image, its mask written as an artifact."""
    mask = (inst == oid + 1).astype(np.uint8) * 255
    ref = f"jobs/{job}/gt_masks/{frame:05d}_{oid}.png"
    (root / ref).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(root / ref), mask)
    x, y, w, h = cv2.boundingRect(mask)
    return Track(frame=frame, box_xyxy=[x, y, x + w, y + h], mask=ref, instance_id=oid)


async def test_ste_drops_a_track_that_moved_to_another_instance(scenes: Scenes) -> None:
    root, scene = scenes.root, load_scene(scenes.root, "synthA")
    gt = load_ground_truth(root, scene)
    by_label: dict[str, list[int]] = {}
    for o in gt.objects:
        if not o.structural:
            by_label.setdefault(o.label, []).append(o.id)
    # two instances of one class that are both well visible in several frames
    pairs = []
    images = {r.index: load_instance_mask(root, scene, r) for r in scene.valid_frames}
    for ids in by_label.values():
        for a in ids:
            for b in ids:
                both = [f for f, im in images.items() if (im == a + 1).sum() > 3000 and (im == b + 1).sum() > 3000]
                if a != b and len(both) >= 3:
                    pairs.append((a, b, both))
    assert pairs, "the synthetic scene has no two visible instances of one class"
    target, other, frames = pairs[0]
    ref_frame, on_frame, off_frame = frames[0], frames[1], frames[-1]
    job = "offtarget"
    reference = _track(root, job, ref_frame, images[ref_frame], target)
    tracks = [_track(root, job, on_frame, images[on_frame], target),
              _track(root, job, off_frame, images[off_frame], other)]
    async with service_stack(root) as clients:
        ctx = FakeContext(job_id=job, data_root=root, clients=clients)
        request = GroundRequest(scene_id="synthA", query="the chair")
        assert await _off_target(new_run(request, scene, ctx), reference, tracks) == {off_frame}


async def test_ste_drops_a_touching_neighbour_whose_box_overlaps_the_target(scenes: Scenes) -> None:
    """Two chairs side by side: their boxes overlap in the image, their masks do not. The off-target check scores
    the track's mask against the reference cloud, so the neighbour is dropped and the target kept."""
    root, scene = scenes.root, load_scene(scenes.root, "synthA")
    gt = load_ground_truth(root, scene)
    images = {r.index: load_instance_mask(root, scene, r) for r in scene.valid_frames}
    pixels = {f: np.bincount(im.ravel(), minlength=len(gt.objects) + 1) for f, im in images.items()}
    found = None
    for f, im in images.items():
        for a in gt.objects:
            for b in gt.objects:
                if a.id >= b.id or a.label != b.label or a.structural or min(pixels[f][a.id + 1],
                                                                             pixels[f][b.id + 1]) < 3000:
                    continue
                ta, tb = _track(root, "touch", f, im, a.id), _track(root, "touch", f, im, b.id)
                if iou_xyxy(ta.box_xyxy, tb.box_xyxy) >= 0.3:
                    ref = next((g for g in images if g != f and pixels[g][a.id + 1] >= 8000), None)
                    other = next((g for g in images if g not in (f, ref) and pixels[g][a.id + 1] >= 8000), None)
                    if ref is not None and other is not None:
                        found = (a.id, b.id, f, ref, other)
    assert found, "the synthetic scene has no two same-class instances whose boxes overlap"
    target, neighbour, frame, ref_frame, on_frame = found
    reference = _track(root, "touch", ref_frame, images[ref_frame], target)
    tracks = [_track(root, "touch", on_frame, images[on_frame], target),
              _track(root, "touch", frame, images[frame], neighbour)]
    async with service_stack(root) as clients:
        ctx = FakeContext(job_id="touch", data_root=root, clients=clients)
        run = new_run(GroundRequest(scene_id="synthA", query="the chair"), scene, ctx)
        assert await _off_target(run, reference, tracks) == {frame}


async def test_result_carries_the_snapped_proposal(scenes: Scenes) -> None:
    """A scene registered with proposals (here its GT boxes, objects.json format): the result names the one that
    best matches the reconstructed box, next to the reconstructed box itself."""
    from tab_scenes.store import save_scene

    gt_ref = "scenes/synthA/gt/objects.json"
    save_scene(scenes.root, load_scene(scenes.root, "synthA").model_copy(
        update={"scene_id": "synthA_props", "proposals": gt_ref}))
    q = next(q for q in scenes.queries["synthA"] if q.unique)
    async with service_stack(scenes.root) as clients:
        r = await _ground(clients, scenes.root, "synthA_props", q.description, "snap")
    assert r.snapped_box is not None and r.snapped_box.proposal_id == q.object_id
    obj = next(o for o in scenes.gt("synthA").objects if o.id == q.object_id)
    assert r.snapped_box.box == pytest.approx([*obj.center, *obj.size])
    assert r.snapped_box.iou == pytest.approx(iou(r.aabb, obj.center, obj.size), abs=1e-6)
