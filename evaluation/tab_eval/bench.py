"""`make bench`: our schedule against the reference-like schedule, same queries, same stack, same latency models.

The simulated VLM costs a fixed time per call plus a time per image and serves C calls at once; the oracle
segmenter costs a time per batch plus a time per frame. Nothing else is slowed down, so the wall-time ratio
measures the schedules (parallel rounds, batching, caching, fewer frames), not the simulators.
"""

from __future__ import annotations

import argparse
import asyncio
import json
from dataclasses import dataclass
from pathlib import Path

from tab_eval.report import to_markdown
from tab_eval.runner import EvalConfig, run_eval
from tab_eval.scoring import Table
from tab_eval.stack import dev_stack
from tab_eval.summary import bench_table, compare, summarise
from tab_eval.synthetic import SceneSpec, clear_model_caches, ensure_scene, load_scene_set, register
from tab_schemas.agent import GroundOptions

#: The latency models (simulated VLM: TAB_SIMVLM_*; oracle vision: TAB_VISION_ORACLE_*).
LATENCY_ENV: dict[str, str] = {
    "TAB_SIMVLM_CALL_LATENCY_MS": "80",
    "TAB_SIMVLM_IMAGE_LATENCY_MS": "20",
    "TAB_SIMVLM_CAPACITY": "8",
    "TAB_VISION_ORACLE_BATCH_COST_S": "0.02",
    "TAB_VISION_ORACLE_FRAME_COST_S": "0.01",
}

BENCH_SCENE = SceneSpec("synth_bench00", 4242, 300, noisy=False)


@dataclass
class BenchResult:
    summary: dict[str, float | int | str]
    tables: list[Table]


def run_bench(args: argparse.Namespace) -> BenchResult:
    """Both schedules over the first `args.queries` queries of the bench scene, `args.concurrency` in flight."""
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
        for schedule in ("ours", "reference"):
            clear_model_caches(data_root, spec.scene_id)  # each schedule starts from a cold cache
            results = out_dir / f"{schedule}.jsonl"
            results.unlink(missing_ok=True)
            options = GroundOptions(schedule=schedule)
            cfg = EvalConfig(base_url=base_url, concurrency=args.concurrency, options=options, progress=True)
            runs[schedule] = asyncio.run(run_eval(queries, gt, results, cfg)).records
    ours, reference = summarise(runs["ours"]), summarise(runs["reference"])
    summary: dict[str, float | int | str] = {
        "queries": len(queries),
        "frames": args.frames,
        "concurrency": args.concurrency,
        **compare(ours, reference),
        "latency_model": json.dumps(LATENCY_ENV, sort_keys=True),
    }
    return BenchResult(summary=summary, tables=[bench_table(ours, reference)])


def write_reports(result: BenchResult, args: argparse.Namespace) -> Path:
    """`bench.json` (the last-line object) and `bench.md` (the table) under `args.out`."""
    out = Path(args.out)
    (out / "bench.json").write_text(json.dumps(result.summary, indent=1))
    (out / "bench.md").write_text("".join(to_markdown(t) for t in result.tables))
    return out / "bench.json"


__all__ = ["BENCH_SCENE", "LATENCY_ENV", "BenchResult", "run_bench", "write_reports"]
