"""`make ablation`: the paper's STE/MGE ablation (Table 4) on noisy synthetic scenes with the realistic simulators.

Each configuration runs the same queries against one dev stack; only `GroundOptions.ste`/`mge` change. The
reported scenes use seeds `REPORT_SEED_BASE + i`; parameters of the pipeline and geometry are tuned only on
`TUNE_SEED_BASE + i` (`--tune`), a disjoint set (docs/evaluation.md).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
from datetime import UTC, datetime
from pathlib import Path

from tab_eval.records import read_results
from tab_eval.report import to_markdown, write_chart
from tab_eval.runner import EvalConfig, run_eval
from tab_eval.scoring import Table
from tab_eval.stack import dev_stack
from tab_eval.summary import ABLATION_CONFIGS, ABLATION_METRICS, ablation_figures, ablation_table
from tab_eval.synthetic import SceneSpec, clear_model_caches, ensure_scene, load_scene_set, register
from tab_schemas.agent import GroundOptions

#: The simulators' realistic profiles (content-dependent errors, docs/simulators.md), no uniform error floor.
SIMULATOR_ENV: dict[str, str] = {
    "TAB_VISION_ORACLE_PROFILE": "realistic",
    "TAB_VISION_ORACLE_SEED": "7",
    "TAB_SIMVLM_PROFILE": "realistic",
    "TAB_SIMVLM_SEED": "7",
}
#: Scene seeds of the reported figures, and the disjoint seeds the method may be tuned on.
REPORT_SEED_BASE = 1000
TUNE_SEED_BASE = 2000


CHUNK = 12


def run_ablation(args: argparse.Namespace) -> tuple[Table, dict[str, float | int], int]:
    data_root = Path(args.data_root).resolve()
    base, prefix = (TUNE_SEED_BASE, "synth_tune") if args.tune else (REPORT_SEED_BASE, "synth_abl")
    specs = [SceneSpec(f"{prefix}{i:02d}", base + i, args.frames, noisy=True) for i in range(args.scenes)]
    for spec in specs:
        ensure_scene(data_root, spec)
        clear_model_caches(data_root, spec.scene_id)
    queries, gt = load_scene_set(data_root, [s.scene_id for s in specs])
    per_scene: dict[str, int] = {}
    chosen = []
    for q in queries:
        if per_scene.get(q.scene_id, 0) < args.queries_per_scene:
            per_scene[q.scene_id] = per_scene.get(q.scene_id, 0) + 1
            chosen.append(q)
    out_dir = Path(args.out) / ("ablation-tune" if args.tune else "ablation")
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {name: out_dir / f"{name}.jsonl" for name, _, _ in ABLATION_CONFIGS}
    if args.fresh:
        for path in files.values():
            path.unlink(missing_ok=True)
    with dev_stack(data_root, SIMULATOR_ENV) as base_url:
        for spec in specs:
            register(base_url, spec.scene_id)
        # configurations interleaved chunk by chunk, so an interrupted run still compares them on equal queries
        for end in range(CHUNK, len(chosen) + CHUNK, CHUNK):
            for name, ste, mge in ABLATION_CONFIGS:
                options = GroundOptions(ste=ste, mge=mge)
                cfg = EvalConfig(base_url=base_url, concurrency=args.concurrency, options=options, progress=False)
                asyncio.run(run_eval(chosen[:end], gt, files[name], cfg))
    figures = ablation_figures({name: read_results(path)[: len(chosen)] for name, path in files.items()})
    return ablation_table(figures), figures, len(chosen)


def write_reports(table: Table, figures: dict[str, float | int], n: int, args: argparse.Namespace) -> list[Path]:
    """`ablation.json` (every figure, what it ran on, when and where), `ablation.md` and `ablation.png`."""
    out = Path(args.out)
    name = "ablation-tune" if args.tune else "ablation"
    paths = [out / f"{name}.json", out / f"{name}.md", out / f"{name}.png"]
    base = TUNE_SEED_BASE if args.tune else REPORT_SEED_BASE
    meta = {"queries": n, "scenes": args.scenes, "frames": args.frames, "scene_seeds": [base, base + args.scenes - 1],
            "simulators": SIMULATOR_ENV, "date": datetime.now(UTC).strftime("%Y-%m-%d"),
            "machine": f"{platform.machine()}, {platform.processor() or platform.system()}, {os.cpu_count()} cores"}
    paths[0].write_text(json.dumps({"meta": meta, "figures": figures}, indent=1) + "\n")
    paths[1].write_text(to_markdown(table) + f"\n{n} queries over {args.scenes} noisy synthetic scenes of "
                        f"{args.frames} frames (seeds {base}..{base + args.scenes - 1}), realistic simulators.\n")
    write_chart(table, paths[2], ABLATION_METRICS)
    return paths


def headline(figures: dict[str, float | int], n: int) -> dict[str, float | int]:
    """The last-line JSON: per row Acc@0.25, Acc@0.5 and mean IoU; the full row by unique and multiple, and its
    paired Acc@0.5 difference to every other row with its interval."""
    out: dict[str, float | int] = {"queries": n}
    for name, _, _ in ABLATION_CONFIGS:
        for key in ("acc25", "acc50", "miou"):
            out[f"{name}_{key}"] = figures.get(f"{name}_{key}", 0.0)
    out["full_unique_acc50"] = figures.get("full_unique_acc50", 0.0)
    out["full_multiple_acc50"] = figures.get("full_multiple_acc50", 0.0)
    out.update({k: v for k, v in figures.items()
                if k.startswith("full_minus_") and k.endswith(("_acc50", "_acc50_ci95"))})
    return out


__all__ = ["REPORT_SEED_BASE", "SIMULATOR_ENV", "TUNE_SEED_BASE", "headline", "run_ablation", "write_reports"]
