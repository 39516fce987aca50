"""`make bench`: our schedule against the authors' (the reference code's call pattern), timed fairly.

Fair by construction:
* the two rows differ only in `GroundOptions.schedule` (tab_agent.pipeline.schedule): same planner (the skill
  executor), same tools, same stack, same queries; the ReAct controller's cost is its own optional row
  (`--controller-row`: our schedule with the ReAct planner), never mixed into a schedule's figures;
* one job at a time, each query from a cold model cache (the services' result caches emptied and the simulated
  VLM server's prefix cache reset), timed from the job's `started_at` to its `finished_at` (queue wait
  excluded); one untimed job per scene first, so that neither row pays for the simulators' own start-up
  (reading ground truth, their in-memory views), which stands for no model cost;
* the simulated models wait as the models they stand for would on one H100, with shared capacity
  (tab_sim.latency: VLM prefill shared by the calls in flight plus decode, vision one batch at a time).
Reported: p50/p95 wall, Acc@0.5 with a 95% bootstrap interval per row, the work ratios beside the time ratio,
the critical path in model-busy seconds, and the repeated-query speed-up (a second, different query on the
same scene right after the first, against the same query from a cold cache).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from statistics import median
from typing import Any

import httpx

from tab_eval.datasets import EvalQuery, GTIndex
from tab_eval.records import ResultRecord
from tab_eval.runner import EvalConfig, run_eval
from tab_eval.stack import dev_stack
from tab_eval.summary import compare, job_seconds, prefilled_tokens, summarise
from tab_eval.synthetic import SceneSpec, clear_model_caches, ensure_scene, load_scene_set, register
from tab_schemas.agent import GroundOptions
from tab_sim.latency import PREFILL_TOKENS_PER_S, bench_env

#: The latency models of both simulators (constants and their sources: tab_sim.latency).
LATENCY_ENV: dict[str, str] = bench_env()
#: The two rows: only the schedule differs. "reference" in the report's keys is the authors' schedule.
ROWS: dict[str, GroundOptions] = {
    "ours": GroundOptions(schedule="ours"),
    "reference": GroundOptions(schedule="authors"),
}
#: The optional controller row: our schedule driven by the ReAct planner (its LLM calls on top).
CONTROLLER_ROW = GroundOptions(schedule="ours", planner="react")
#: Clean synthetic scenes of the bench (seeds fixed); `--scenes` takes the first N.
BENCH_SCENES = (SceneSpec("synth_bench00", 4242, 300, noisy=False), SceneSpec("synth_bench01", 4243, 300, noisy=False))
#: The last-line keys the issue asks for, always present.
HEADLINE = ("ours_p50_s", "reference_p50_s", "speedup_p50", "ours_acc50", "reference_acc50", "acc50_ci95",
            "timing_basis", "concurrency", "ratio_vlm_calls", "ratio_prompt_tokens", "ratio_vision_frames",
            "repeat_query_speedup")  # fmt: skip
#: The stages a repeated pair's breakdown shows (the job's `timings`); the rest of the job is summed as "other".
REPEAT_STAGES = ("parse", "coarse_filter", "fine_filter", "score", "reference_view", "ste", "mge", "reconstruct")


@dataclass
class BenchContext:
    base_url: str
    data_root: Path
    gt: GTIndex
    out_dir: Path
    simvlm_url: str | None = None

    def cold(self, scene_id: str) -> None:
        """Every model cache of the scene empty: the services' result caches and the VLM server's prefix cache."""
        clear_model_caches(self.data_root, scene_id)
        if self.simvlm_url:
            httpx.post(f"{self.simvlm_url}/reset_prefix_cache", timeout=10).raise_for_status()


def pick_queries(queries: list[EvalQuery], scene_ids: list[str], n: int) -> list[EvalQuery]:
    """The first `n` queries taken round-robin over the scenes, so every scene is represented."""
    per_scene = {s: [q for q in queries if q.scene_id == s] for s in scene_ids}
    out: list[EvalQuery] = []
    for i in range(max((len(v) for v in per_scene.values()), default=0)):
        for s in scene_ids:
            if i < len(per_scene[s]) and len(out) < n:
                out.append(per_scene[s][i])
    return out


def repeat_pairs(queries: list[EvalQuery]) -> list[tuple[EvalQuery, EvalQuery]]:
    """Per scene, a first query and a different query about the same object class (a user's follow-up: 'the
    other chair'; another object where the scene has one, else another description of the same object), so that
    what the first computed can serve the second."""
    pairs: list[tuple[EvalQuery, EvalQuery]] = []
    for scene in dict.fromkeys(q.scene_id for q in queries):
        mine = [q for q in queries if q.scene_id == scene]
        same_class = [(a, b) for a in mine for b in mine
                      if a.query_id != b.query_id and a.object_name and a.object_name == b.object_name]
        other_object = [(a, b) for a, b in same_class if a.object_id != b.object_id]
        if other_object or same_class:
            pairs.append((other_object or same_class)[0])
    return pairs


def _one(ctx: BenchContext, q: EvalQuery, options: GroundOptions, results: Path, *, cold: bool) -> ResultRecord:
    if cold:
        ctx.cold(q.scene_id)
    cfg = EvalConfig(base_url=ctx.base_url, concurrency=1, options=options, progress=False)
    rows = asyncio.run(run_eval([q], ctx.gt, results, cfg)).records
    if not rows:
        raise RuntimeError(f"query {q.query_id} was skipped: {results} already holds it")
    return rows[0]


def warm_up(ctx: BenchContext, queries: list[EvalQuery], scene_ids: list[str]) -> None:
    """One untimed job per scene (its last query), so the simulators have read the scene before any timed job;
    every timed job then starts from cold model caches anyway."""
    results = ctx.out_dir / "warm_up.jsonl"
    results.unlink(missing_ok=True)
    for scene in scene_ids:
        mine = [q for q in queries if q.scene_id == scene]
        if mine:
            _one(ctx, mine[-1], ROWS["ours"], results, cold=True)
    results.unlink(missing_ok=True)


def run_row(ctx: BenchContext, name: str, options: GroundOptions, queries: list[EvalQuery]) -> list[ResultRecord]:
    """One row: every query alone, each from a cold model cache."""
    results = ctx.out_dir / f"{name}.jsonl"
    results.unlink(missing_ok=True)
    records = []
    for i, q in enumerate(queries):
        records.append(_one(ctx, q, options, results, cold=True))
        print(f"  {name} {i + 1}/{len(queries)}: {job_seconds(records[-1]):.1f} s", flush=True)
    return records


def repeat_breakdown(cold: ResultRecord, warm: ResultRecord) -> dict[str, Any]:
    """Where a repeated pair's time goes: seconds per stage of cold B and warm B, and the VLM prompt tokens each
    prefilled. `warm_prefill_floor_s` is warm B's prefilled tokens at the whole prefill rate of the latency model
    (`tab_sim.latency.PREFILL_TOKENS_PER_S`): no schedule of those prompts finishes sooner, which bounds what the
    caches can give the pair (cold B over that floor) until the prompts themselves change."""
    stages: dict[str, dict[str, float]] = {}
    for name, record in (("cold", cold), ("warm", warm)):
        timings = record.timings or {}
        shown = {stage: float(timings.get(stage, 0.0)) for stage in REPEAT_STAGES}
        shown["other"] = max(0.0, job_seconds(record) - sum(shown.values()))
        for stage, seconds in shown.items():
            stages.setdefault(stage, {})[name] = round(seconds, 3)
    cold_tokens, warm_tokens = prefilled_tokens(cold.accounting), prefilled_tokens(warm.accounting)
    return {"stages": stages, "cold_prefilled_tokens": cold_tokens, "warm_prefilled_tokens": warm_tokens,
            "warm_prefill_floor_s": round(warm_tokens / PREFILL_TOKENS_PER_S, 3)}


def run_repeats(ctx: BenchContext, queries: list[EvalQuery]) -> dict[str, Any]:
    """For each pair (A, B): B from a cold cache, then A cold and B right after it; speed-up = cold B / warm B,
    with `repeat_breakdown` beside it."""
    pairs = repeat_pairs(queries)
    cold_file, warm_file = ctx.out_dir / "repeat_cold.jsonl", ctx.out_dir / "repeat_warm.jsonl"
    first_file = ctx.out_dir / "repeat_first.jsonl"
    for path in (cold_file, warm_file, first_file):
        path.unlink(missing_ok=True)
    speedups, detail = [], []
    for a, b in pairs:
        cold = _one(ctx, b, ROWS["ours"], cold_file, cold=True)
        _one(ctx, a, ROWS["ours"], first_file, cold=True)
        warm = _one(ctx, b, ROWS["ours"], warm_file, cold=False)
        speedup = job_seconds(cold) / job_seconds(warm) if job_seconds(warm) > 0 else 0.0
        speedups.append(speedup)
        detail.append({"scene": b.scene_id, "first": a.query_id, "second": b.query_id,
                       "cold_s": round(job_seconds(cold), 3), "warm_s": round(job_seconds(warm), 3),
                       "speedup": round(speedup, 3), **repeat_breakdown(cold, warm)})
    return {"repeat_query_speedup": round(median(speedups), 3) if speedups else None, "repeat_pairs": detail}


def run_bench(args: argparse.Namespace) -> dict[str, Any]:
    """Both rows (and the optional controller row) over `args.queries` queries of `args.scenes` scenes."""
    data_root = Path(args.data_root).resolve()
    specs = [SceneSpec(s.scene_id, s.seed, args.frames, s.noisy) for s in BENCH_SCENES[: args.scenes]]
    for spec in specs:
        ensure_scene(data_root, spec)
    scene_ids = [s.scene_id for s in specs]
    all_queries, gt = load_scene_set(data_root, scene_ids)
    queries = pick_queries(all_queries, scene_ids, args.queries)
    out_dir = Path(args.out) / "bench"
    out_dir.mkdir(parents=True, exist_ok=True)
    urls: dict[str, str] = {}
    with dev_stack(data_root, LATENCY_ENV, urls=urls) as base_url:
        for scene_id in scene_ids:
            register(base_url, scene_id)
        ctx = BenchContext(base_url, data_root, gt, out_dir, simvlm_url=urls.get("simvlm"))
        warm_up(ctx, all_queries, scene_ids)
        rows = {name: run_row(ctx, name, options, queries) for name, options in ROWS.items()}
        controller = run_row(ctx, "controller", CONTROLLER_ROW, queries) if args.controller_row else None
        repeats = run_repeats(ctx, all_queries)
    ours, reference = summarise(rows["ours"]), summarise(rows["reference"])
    summary: dict[str, Any] = {
        "queries": len(queries),
        "scenes": len(scene_ids),
        "frames": args.frames,
        "timing_basis": "started_to_finished",
        "concurrency": 1,
        "planner": "skill",
        "reference_schedule": "authors",
        **compare(ours, reference),
        **repeats,
        "latency_model": LATENCY_ENV,
        "date": datetime.now(UTC).strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {platform.processor() or platform.system()}, {os.cpu_count()} cores",
    }
    if controller is not None:
        summary.update(summarise(controller).as_dict("controller"))
    missing = [k for k in HEADLINE if k not in summary]
    if missing:
        raise AssertionError(f"bench summary lacks {missing}")
    return summary


def write_report(summary: dict[str, Any], out: Path) -> Path:
    """`bench.json`: the report the README's and docs/evaluation.md's bench tables are generated from."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bench.json"
    path.write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
    return path


__all__ = [
    "BENCH_SCENES",
    "CONTROLLER_ROW",
    "HEADLINE",
    "LATENCY_ENV",
    "REPEAT_STAGES",
    "ROWS",
    "pick_queries",
    "repeat_breakdown",
    "repeat_pairs",
    "run_bench",
    "write_report",
]
