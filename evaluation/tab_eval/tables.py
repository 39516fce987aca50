"""The bench and ablation tables of README.md and docs/evaluation.md, generated from var/reports/*.json.

Pure functions (report dict in, Markdown out) plus the marker splice, so that the documentation shows exactly
what the committed reports hold: `python scripts/report_tables.py --write` regenerates every table and
tests/eval/test_report_tables.py fails when a committed table no longer matches its committed report.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tab_eval.report import to_markdown
from tab_eval.summary import ablation_table


def _f(value: Any, digits: int = 1) -> str:
    return "–" if value is None else f"{float(value):.{digits}f}"


def _ci(pair: list[float] | None) -> str:
    return "–" if not pair else f"[{pair[0]:.2f}, {pair[1]:.2f}]"


def bench_markdown(r: dict[str, Any]) -> str:
    """The speed table: time, accuracy with its interval, and the work beside the time."""
    ci = r.get("acc50_ci95") or {}
    rows = [
        ("wall time p50 / p95 (started → finished)", f"**{_f(r['ours_p50_s'])} s / {_f(r['ours_p95_s'])} s**",
         f"{_f(r['reference_p50_s'])} s / {_f(r['reference_p95_s'])} s", f"**{_f(r['speedup_p50'], 2)}×** (p50)"),
        ("Acc@0.5 [95% bootstrap interval]", f"{_f(r['ours_acc50'], 2)} {_ci(ci.get('ours'))}",
         f"{_f(r['reference_acc50'], 2)} {_ci(ci.get('reference'))}", f"{r['acc50_delta']:+.2f}"),
        ("VLM calls", _f(r["ours_vlm_calls"]), _f(r["reference_vlm_calls"]), f"{_f(r['ratio_vlm_calls'], 2)}×"),
        ("VLM prompt tokens", f"{r['ours_vlm_prompt_tokens']:,.0f}", f"{r['reference_vlm_prompt_tokens']:,.0f}",
         f"{_f(r['ratio_prompt_tokens'], 2)}×"),
        ("VLM prompt tokens prefilled (not from the prefix cache)", f"{r.get('ours_vlm_prefilled_tokens', 0):,.0f}",
         f"{r.get('reference_vlm_prefilled_tokens', 0):,.0f}", f"{_f(r.get('ratio_vlm_prefilled_tokens'), 2)}×"),
        ("VLM images", _f(r["ours_vlm_images"]), _f(r["reference_vlm_images"]), f"{_f(r['ratio_vlm_images'], 2)}×"),
        ("vision frames computed", _f(r["ours_vision_frames"]), _f(r["reference_vision_frames"]),
         f"{_f(r['ratio_vision_frames'], 2)}×"),
        ("model-busy seconds", _f(r["ours_model_busy_s"]), _f(r["reference_model_busy_s"]),
         f"{_f(r['ratio_model_busy_s'], 2)}×"),
        ("critical path (model-busy s)", _f(r["ours_critical_path_s"]), _f(r["reference_critical_path_s"]),
         f"{_f(r['ratio_critical_path_s'], 2)}×"),
    ]
    lines = ["| per query (means unless a percentile) | ours | authors' schedule | reference / ours |",
             "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    if "controller_p50_s" in r:
        lines.append(f"| ReAct controller row (our schedule): p50, planner calls | {_f(r['controller_p50_s'])} s, "
                     f"{_f(r['controller_planner_calls'])} | – | – |")
    repeat = r.get("repeat_query_speedup")
    lines += [
        "",
        f"{r['queries']} queries over {r['scenes']} clean synthetic scenes of {r['frames']} frames, one job at a "
        f"time ({r['timing_basis'].replace('_', ' ')}), same planner ({r['planner']}) in both rows, each query "
        "from a cold model cache; simulated models with the shared-capacity latency models of "
        "`tab_sim.latency`. Repeated query (a second, different query on the same scene right after the first, "
        f"against the same query from a cold cache): **{_f(repeat, 2)}×** faster."
        + (f" Measured {r['date']} on {r['machine']}." if "date" in r else ""),
    ]
    return "\n".join(lines) + "\n"


_STAGE_NAMES = {"parse": "query parsing", "coarse_filter": "coarse filter", "fine_filter": "fine filter",
                "score": "scoring", "reference_view": "reference view (Set-of-Marks)", "ste": "STE", "mge": "MGE",
                "reconstruct": "reconstruction", "other": "other (target box, final build, render, gaps)"}


def repeat_markdown(r: dict[str, Any]) -> str:
    """The repeated pairs of `bench.json`, stage by stage: cold B against warm B (after A), the VLM tokens each
    prefilled, and the ceiling that warm B's prefill puts on the pair's speed-up (`tab_eval.bench.repeat_breakdown`)."""
    pairs = [p for p in r.get("repeat_pairs") or [] if "stages" in p]
    if not pairs:
        return "This bench report has no per-stage breakdown of its repeated pairs.\n"
    head = "| seconds per stage | " + " | ".join(f"{p['scene']}: cold | warm" for p in pairs) + " |"
    lines = [head, "|---|" + "---|---|" * len(pairs)]
    stages = pairs[0]["stages"]  # bench.json sorts its keys: the pipeline's order where a stage is named here
    for stage in [*(s for s in _STAGE_NAMES if s in stages), *(s for s in stages if s not in _STAGE_NAMES)]:
        cells = [f"{_f(p['stages'][stage]['cold'], 2)} | {_f(p['stages'][stage]['warm'], 2)}" for p in pairs]
        lines.append(f"| {_STAGE_NAMES.get(stage, stage)} | " + " | ".join(cells) + " |")
    rows = [
        ("**job (started → finished)**", lambda p: f"**{_f(p['cold_s'], 2)}** | **{_f(p['warm_s'], 2)}**"),
        ("VLM prompt tokens prefilled", lambda p: f"{p['cold_prefilled_tokens']:,} | {p['warm_prefilled_tokens']:,}"),
        ("speed-up (cold / warm) · ceiling (cold / warm's prefill floor)",
         lambda p: f"{_f(p['speedup'], 2)}× | {_f(p['cold_s'] / p['warm_prefill_floor_s'], 2)}×"
         if p["warm_prefill_floor_s"] > 0 else f"{_f(p['speedup'], 2)}× | –"),
    ]
    lines += [f"| {label} | " + " | ".join(cell(p) for p in pairs) + " |" for label, cell in rows]
    firsts = "; ".join(f"{p['scene']}: `{p['second']}` after `{p['first']}`" for p in pairs)
    lines += ["", f"Pairs (B after A): {firsts}. The prefill floor is warm B's prefilled tokens at the whole prefill "
              "rate of the latency model: no schedule of the same prompts is faster."
              + (f" Measured {r['date']} on {r['machine']}." if "date" in r else "")]
    return "\n".join(lines) + "\n"


def ablation_markdown(r: dict[str, Any]) -> str:
    """The ablation table of `tab_eval.summary.ablation_table` (the paper's Table 4 shape, with intervals), what
    it ran on, and the verdict on the paper's claim (both expansions together best), from `ablation.json` as
    `make ablation` writes it."""
    meta = r["meta"]
    seeds = meta.get("scene_seeds") or ["?", "?"]
    return (to_markdown(ablation_table(r["figures"])) + f"\n{meta['queries']} queries over {meta['scenes']} noisy "
            f"synthetic scenes of {meta['frames']} frames (seeds {seeds[0]}..{seeds[-1]}), realistic simulators, "
            f"{meta.get('date', '?')}.{ablation_verdict(r['figures'])}\n")


_ROW_NAMES = {"none": "no expansion", "mge": "MGE alone", "ste": "STE alone"}


def ablation_verdict(figures: dict[str, Any]) -> str:
    """One sentence per other row: is the full row ahead at Acc@0.5, and does the paired interval of the lead
    exclude 0 (a clear lead) or hold it (within the noise of these queries)? Empty for reports without the paired
    figures."""
    parts = []
    for name, label in _ROW_NAMES.items():
        key = f"full_minus_{name}_acc50"
        if key not in figures:
            continue
        diff, (lo, hi) = float(figures[key]), figures[f"{key}_ci95"]
        if lo > 0:
            verdict = "a clear lead: its paired interval excludes 0"
        elif hi < 0:
            verdict = "behind it: its paired interval excludes 0"
        else:
            verdict = "within the noise of these queries: its paired interval holds 0"
        parts.append(f"over {label} {100 * diff:+.1f} points at Acc@0.5, {verdict}")
    if not parts:
        return ""
    text = " The full row versus each other row, paired by query: " + "; ".join(parts) + "."
    if "full_fail50_poor_extent" in figures and "mge_fail50_poor_extent" in figures:
        text += (f" Of the full row's misses at 0.5, {figures['full_fail50_wrong_instance']} are boxes disjoint from"
                 " the target (another object's: mostly a wrong reference view or mark, which no expansion repairs)"
                 f" and {figures['full_fail50_poor_extent']} the target with a poor box; MGE alone has"
                 f" {figures['mge_fail50_poor_extent']} such poor boxes, the room that adding STE to it has here.")
    return text


#: Marker name -> (report file under var/reports, renderer).
TABLES: dict[str, tuple[str, Callable[[dict[str, Any]], str]]] = {
    "bench": ("bench.json", bench_markdown),
    "repeat": ("bench.json", repeat_markdown),
    "ablation": ("ablation.json", ablation_markdown),
}


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}-table:begin -->", f"<!-- {name}-table:end -->"


def render(reports: Path, name: str) -> str:
    file, renderer = TABLES[name]
    return renderer(json.loads((reports / file).read_text()))


def splice(text: str, name: str, table: str) -> str:
    """`text` with the block between `name`'s markers replaced by `table`; unchanged if it has no markers."""
    begin, end = markers(name)
    if begin not in text:
        return text
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{table}{end}{tail}"


def current(text: str, name: str) -> str | None:
    """The block between `name`'s markers, or None when the document has none."""
    begin, end = markers(name)
    if begin not in text:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].removeprefix("\n")


__all__ = [
    "TABLES",
    "ablation_markdown",
    "ablation_verdict",
    "bench_markdown",
    "current",
    "markers",
    "render",
    "splice",
]
