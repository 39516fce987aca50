"""`make bench`: our schedule against the reference-like schedule, same queries, same stack, same latency models.

The simulated VLM costs a fixed time per call plus a time per image and serves C calls at once; the oracle
segmenter costs a time per batch plus a time per frame (batching amortises the per-batch part, as a GPU does).
The costs are set so that model latency, not the simulators' own CPU work on a small machine, dominates a job:
the ratio then measures the schedules (parallel rounds, batching, caching, fewer frames).

The reference row is `schedule='reference'` with the `react` planner, the reference code's call pattern
(tab-reference-notes 1.3 and 5.3): an LLM controller step per tool, every model call sequential and batch 1,
nothing cached. Its jobs have one call in flight each, so `REFERENCE_CONCURRENCY` (= the VLM capacity) of them
run at once without queueing at the servers; ours run one at a time (each uses the whole capacity).
"""

from __future__ import annotations

import argparse
import asyncio
import json
from dataclasses import dataclass
from pathlib import Path

from tab_eval.records import ResultRecord
from tab_eval.report import to_markdown
from tab_eval.runner import EvalConfig, run_eval
from tab_eval.scoring import Table
from tab_eval.stack import dev_stack
from tab_eval.summary import bench_table, compare, summarise
from tab_eval.synthetic import SceneSpec, clear_model_caches, ensure_scene, load_scene_set, register
from tab_schemas.agent import GroundOptions

#: The latency models (simulated VLM: TAB_SIMVLM_*; oracle vision: TAB_VISION_ORACLE_*).
#: A 7B-class VLM on one GPU: ~0.4 s per call plus 20 ms per image, 8 calls batched at once; SAM3-class
#: segmentation: 45 ms for one frame, 15 ms per frame more in a batch.
LATENCY_ENV: dict[str, str] = {
    "TAB_SIMVLM_CALL_LATENCY_MS": "400",
    "TAB_SIMVLM_IMAGE_LATENCY_MS": "20",
    "TAB_SIMVLM_CAPACITY": "8",
    "TAB_VISION_ORACLE_BATCH_COST_S": "0.03",
    "TAB_VISION_ORACLE_FRAME_COST_S": "0.015",
}
#: Reference jobs in flight: each has one model call in flight, so up to the VLM capacity never queue.
REFERENCE_CONCURRENCY = int(LATENCY_ENV["TAB_SIMVLM_CAPACITY"])
#: The options of each row; the reference row imitates the reference code's controller and call pattern.
ROWS: dict[str, GroundOptions] = {
    "ours": GroundOptions(schedule="ours"),
    "reference": GroundOptions(schedule="reference", planner="react"),
}

BENCH_SCENE = SceneSpec("synth_bench00", 4242, 300, noisy=False)


@dataclass
class BenchResult:
    summary: dict[str, float | int | str]
    tables: list[Table]


def run_bench(args: argparse.Namespace) -> BenchResult:
    """Both schedules over the first `args.queries` queries of the bench scene (ours: `args.concurrency` in
    flight; reference: `REFERENCE_CONCURRENCY`)."""
    data_root = Path(args.data_root).resolve()
    spec = SceneSpec(BENCH_SCENE.scene_id, BENCH_SCENE.seed, args.frames, BENCH_SCENE.noisy)
    ensure_scene(data_root, spec)
    queries, gt = load_scene_set(data_root, [spec.scene_id])
    queries = queries[: args.queries]
    out_dir = Path(args.out) / "bench"
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = {}
    with dev_stack(data_root, LATENCY_ENV) as base_url:
        register(base_url, spec.scene_id)
        for schedule, options in ROWS.items():
            clear_model_caches(data_root, spec.scene_id)  # each schedule starts from a cold cache
            results = out_dir / f"{schedule}.jsonl"
            results.unlink(missing_ok=True)
            concurrency = REFERENCE_CONCURRENCY if schedule == "reference" else args.concurrency
            cfg = EvalConfig(base_url=base_url, concurrency=concurrency, options=options, progress=True)
            runs[schedule] = asyncio.run(run_eval(queries, gt, results, cfg)).records
    ours, reference = summarise(runs["ours"]), summarise(runs["reference"])
    budget = {f"{row}_{key}_max": value for row in runs for key, value in per_job_max(runs[row]).items()}
    summary: dict[str, float | int | str] = {
        "queries": len(queries),
        "frames": args.frames,
        "concurrency": args.concurrency,
        "reference_concurrency": REFERENCE_CONCURRENCY,
        **compare(ours, reference),
        **budget,
        "latency_model": json.dumps(LATENCY_ENV, sort_keys=True),
    }
    return BenchResult(summary=summary, tables=[bench_table(ours, reference)])


def per_job_max(records: list[ResultRecord]) -> dict[str, int]:
    """The worst job's VLM calls and segmented frame-prompt pairs: the issue's per-job budget (80 and 330 on a
    300-frame scene) is a bound on every job, not on the mean."""
    accs = [r.accounting or {} for r in records]
    vlm = [int((a.get("vlm") or {}).get("model_calls", 0)) for a in accs]
    vision = [int((a.get("vision") or {}).get("frames", 0)) - int((a.get("vision") or {}).get("cache_hits", 0))
              for a in accs]
    return {"vlm_calls": max(vlm, default=0), "vision_frames": max(vision, default=0)}


def write_reports(result: BenchResult, args: argparse.Namespace) -> Path:
    """`bench.json` (the last-line object) and `bench.md` (the table) under `args.out`."""
    out = Path(args.out)
    (out / "bench.json").write_text(json.dumps(result.summary, indent=1))
    (out / "bench.md").write_text("".join(to_markdown(t) for t in result.tables))
    return out / "bench.json"


__all__ = [
    "BENCH_SCENE",
    "LATENCY_ENV",
    "REFERENCE_CONCURRENCY",
    "ROWS",
    "BenchResult",
    "per_job_max",
    "run_bench",
    "write_reports",
]
