"""The bench's query plan: every scene represented, and repeated-query pairs that share what caches can serve."""

from __future__ import annotations

from tab_eval.bench import HEADLINE, REPEAT_STAGES, ROWS, pick_queries, repeat_breakdown, repeat_pairs
from tab_eval.datasets import EvalQuery
from tab_eval.records import ResultRecord
from tab_sim.latency import PREFILL_TOKENS_PER_S


def _q(scene: str, oid: int, name: str, k: int) -> EvalQuery:
    return EvalQuery(query_id=f"{scene}:{oid}:{k}", benchmark="synthetic", scene_id=scene, object_id=oid,
                     object_name=name, description=f"the {name} number {k}")


def test_queries_are_taken_round_robin_over_the_scenes() -> None:
    qs = [_q("a", i, "chair", i) for i in range(5)] + [_q("b", i, "table", i) for i in range(2)]
    picked = pick_queries(qs, ["a", "b"], 5)
    assert [q.scene_id for q in picked] == ["a", "b", "a", "b", "a"]


def test_repeat_pairs_prefer_another_object_of_the_same_class() -> None:
    qs = [_q("a", 1, "chair", 0), _q("a", 1, "chair", 1), _q("a", 2, "chair", 2), _q("b", 5, "lamp", 0),
          _q("b", 5, "lamp", 1), _q("c", 7, "sofa", 0)]
    pairs = {first.scene_id: (first, second) for first, second in repeat_pairs(qs)}
    assert set(pairs) == {"a", "b"}  # scene c has no second query of its class
    first, second = pairs["a"]
    assert first.object_name == second.object_name and first.object_id != second.object_id
    first, second = pairs["b"]
    assert first.object_id == second.object_id and first.query_id != second.query_id


def test_the_rows_differ_only_in_their_schedule() -> None:
    ours, authors = ROWS["ours"].model_dump(), ROWS["reference"].model_dump()
    assert {k for k in ours if ours[k] != authors[k]} == {"schedule"}
    assert {"timing_basis", "concurrency", "acc50_ci95", "repeat_query_speedup"} <= set(HEADLINE)


def _run(job_s: float, timings: dict[str, float], prompt: int, cached: int) -> ResultRecord:
    return ResultRecord(scene_id="s", object_id=1, query="q", type="unique", gt_bbox=[0.0] * 6,
                        pred_bbox=[0.0] * 6, iou=1.0, job_s=job_s, timings={**timings, "total": job_s},
                        accounting={"vlm": {"prompt_tokens": prompt, "cached_prompt_tokens": cached}})


def test_the_repeat_breakdown_splits_each_job_by_stage_and_bounds_the_pair_by_warm_prefill() -> None:
    cold = _run(10.0, {"parse": 1.5, "coarse_filter": 5.0, "ste": 2.0, "queue_wait": 0.1}, 60_000, 10_000)
    warm = _run(5.0, {"parse": 1.4, "coarse_filter": 2.0, "ste": 1.0}, 60_000, 42_000)
    out = repeat_breakdown(cold, warm)
    assert set(out["stages"]) == {*REPEAT_STAGES, "other"}
    assert out["stages"]["coarse_filter"] == {"cold": 5.0, "warm": 2.0}
    assert out["stages"]["other"] == {"cold": 1.5, "warm": 0.6}  # the job minus the shown stages
    assert (out["cold_prefilled_tokens"], out["warm_prefilled_tokens"]) == (50_000, 18_000)
    assert out["warm_prefill_floor_s"] == round(18_000 / PREFILL_TOKENS_PER_S, 3)
