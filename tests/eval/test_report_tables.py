"""The documentation's bench and ablation tables are what the committed report files say (no drift)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from tab_eval.tables import (
    TABLES,
    ablation_markdown,
    ablation_verdict,
    bench_markdown,
    current,
    render,
    repeat_markdown,
    splice,
)

ROOT = Path(__file__).resolve().parents[2]
REPORTS = ROOT / "var" / "reports"
DOCUMENTS = (ROOT / "README.md", ROOT / "docs" / "evaluation.md")
#: The documents that must carry each table (the repeated pairs' breakdown is detail for docs/evaluation.md).
REQUIRED = {"bench": DOCUMENTS, "ablation": DOCUMENTS, "repeat": (ROOT / "docs" / "evaluation.md",)}


def test_every_table_has_a_home() -> None:
    assert set(REQUIRED) == set(TABLES)


@pytest.mark.parametrize("name", sorted(TABLES))
@pytest.mark.parametrize("doc", DOCUMENTS, ids=lambda p: p.name)
def test_committed_tables_match_the_committed_reports(doc: Path, name: str) -> None:
    report = REPORTS / TABLES[name][0]
    assert report.is_file(), f"{report} is not committed"
    block = current(doc.read_text(), name)
    if block is None:
        assert doc not in REQUIRED[name], f"{doc.name} has no {name} table markers"
        return
    assert block == render(REPORTS, name), f"{doc.name}'s {name} table is stale: run `make tables`"


def test_a_changed_report_changes_the_table() -> None:
    bench = json.loads((REPORTS / "bench.json").read_text())
    slower = copy.deepcopy(bench)
    slower["ours_p50_s"] = bench["ours_p50_s"] + 1.0
    assert bench_markdown(slower) != bench_markdown(bench)
    ablation = json.loads((REPORTS / "ablation.json").read_text())
    worse = copy.deepcopy(ablation)
    worse["figures"]["full_acc50"] = ablation["figures"]["full_acc50"] + 0.5
    assert ablation_markdown(worse) != ablation_markdown(ablation)


def test_the_repeat_breakdown_shows_each_pair_by_stage_and_its_prefill_ceiling() -> None:
    stages = {s: {"cold": 1.0, "warm": 0.5} for s in ("parse", "coarse_filter", "fine_filter", "score",
                                                       "reference_view", "ste", "mge", "reconstruct", "other")}
    pair = {"scene": "s0", "first": "q:a", "second": "q:b", "cold_s": 9.0, "warm_s": 4.5, "speedup": 2.0,
            "stages": stages, "cold_prefilled_tokens": 30000, "warm_prefilled_tokens": 12000,
            "warm_prefill_floor_s": 2.0}
    text = repeat_markdown({"repeat_pairs": [pair, {**pair, "scene": "s1", "warm_prefill_floor_s": 0.0}]})
    assert "| seconds per stage | s0: cold | warm | s1: cold | warm |" in text
    assert "| STE | 1.00 | 0.50 | 1.00 | 0.50 |" in text
    assert "| VLM prompt tokens prefilled | 30,000 | 12,000 |" in text
    assert "| 2.00× | 4.50× | 2.00× | – |" in text  # ceiling 9.0 / 2.0; none without a floor
    assert "`q:b` after `q:a`" in text
    assert "no per-stage breakdown" in repeat_markdown({"repeat_pairs": [{"scene": "s0", "speedup": 1.5}]})


def test_splice_replaces_only_the_marked_block() -> None:
    text = "intro\n<!-- bench-table:begin -->\nold\n<!-- bench-table:end -->\noutro\n"
    out = splice(text, "bench", "new\n")
    assert out == "intro\n<!-- bench-table:begin -->\nnew\n<!-- bench-table:end -->\noutro\n"
    assert current(out, "bench") == "new\n" and splice("no markers", "bench", "x") == "no markers"


def test_the_ablation_verdict_says_whether_each_lead_clears_its_paired_interval() -> None:
    figures = {"full_minus_none_acc50": 0.09, "full_minus_none_acc50_ci95": [0.04, 0.14],
               "full_minus_mge_acc50": 0.008, "full_minus_mge_acc50_ci95": [-0.017, 0.042],
               "full_minus_ste_acc50": -0.05, "full_minus_ste_acc50_ci95": [-0.09, -0.01]}  # fmt: skip
    text = ablation_verdict(figures)
    assert "over no expansion +9.0 points at Acc@0.5, a clear lead" in text
    assert "over MGE alone +0.8 points at Acc@0.5, within the noise" in text
    assert "over STE alone -5.0 points at Acc@0.5, behind it" in text
    assert ablation_verdict({}) == ""
    misses = {"full_fail50_wrong_instance": 9, "full_fail50_poor_extent": 3, "mge_fail50_poor_extent": 4}
    assert "9 are boxes disjoint from the target" in ablation_verdict({**figures, **misses})
    assert "MGE alone has 4 such poor boxes" in ablation_verdict({**figures, **misses})
