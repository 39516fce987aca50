"""`python -m tab_eval score` on reference-format files: tables, then one JSON object on the last line."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tab_eval.metrics import bootstrap_ci
from tab_eval.records import ResultRecord
from tab_eval.report import write_chart
from tab_eval.summary import ABLATION_METRICS, ablation_figures, ablation_table, compare, paired_difference, summarise


def run_score(*args: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "tab_eval", "score", *args], capture_output=True, text=True, check=True
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_score_reference_scanrefer_file_with_official_split(tmp_path: Path, shared_data: Path) -> None:
    box = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
    rows = [  # scene0011_00 object 3 ... real (scene, object) pairs of the 250 subset pick the official flag
        {"scene_id": "scene0527_00", "object_id": 11, "query": "a", "type": "unique", "gt_bbox": box,
         "pred_bbox": box, "iou": 0.4959, "matched_iou": 0.0},
        {"scene_id": "scene0606_00", "object_id": 27, "query": "b", "type": "multiple", "gt_bbox": box,
         "pred_bbox": "N/A", "iou": 0, "matched_iou": 0.0},
    ]  # fmt: skip
    path = tmp_path / "scanref_results.json"
    path.write_text(json.dumps(rows))
    flat = run_score(str(path), "--official", str(shared_data / "vg250_subsets/vlm_grounder_scanrefer_250.csv"))
    assert flat["scanrefer_overall_acc50_rounded"] == 0.5 and flat["scanrefer_overall_acc50_raw"] == 0.0
    assert flat["scanrefer_unique_rawlabel_n"] == 1
    assert flat["scanrefer_unique_official_n"] == 0 and flat["scanrefer_multiple_official_n"] == 2
    assert flat["scanrefer_fail_no_box"] == 1


def test_score_reference_nr3d_file_snaps_with_gt(tmp_path: Path, shared_data: Path) -> None:
    gt_file = shared_data / "vg250_subsets/gt_objects_250scenes.json"
    objects = json.loads(gt_file.read_text())["scenes"]["scene0351_00"]
    target = objects[0]
    pred = [*(np.asarray(target["center"]) + 0.02).tolist(), *target["size"]]
    row = {"scene_id": "scene0351_00", "object_id": 0, "query": "it is the chair by itself", "type": "multiple",
           "easy_or_hard": "hard", "dep_or_indep": "indep", "gt_bbox": [*target["center"], *target["size"]],
           "pred_bbox": pred, "iou": 0.9, "matched_gt_bbox": pred}  # fmt: skip
    na = {**row, "pred_bbox": "N/A", "iou": 0, "easy_or_hard": "easy"}
    path = tmp_path / "nr3d_results.json"
    path.write_text(json.dumps([row, na]))
    flat = run_score(str(path), "--gt", str(gt_file))
    assert flat["nr3d_overall_acc"] == 0.5 and flat["nr3d_hard_acc"] == 1.0 and flat["nr3d_easy_acc"] == 0.0


def _rec(wall: float, iou: float | None, vlm_calls: int, query: str = "q") -> ResultRecord:
    box = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
    return ResultRecord(
        scene_id="s", object_id=0, query=query, type="unique", gt_bbox=box, pred_bbox=box if iou is not None else "N/A",
        iou=iou or 0.0, wall_s=wall, accounting={"vlm": {"model_calls": vlm_calls, "images": 2 * vlm_calls},
                                                 "vision": {"frames": 10}, "critical_path_rounds": vlm_calls},
    )  # fmt: skip


def test_bench_summary_percentiles_and_ratios() -> None:
    ours = summarise([_rec(1.0, 0.6, 4), _rec(2.0, 0.6, 4), _rec(3.0, None, 4)])
    ref = summarise([_rec(10.0, 0.6, 40), _rec(20.0, 0.6, 40), _rec(30.0, None, 40)])
    assert ours.p50_s == 2.0 and ours.acc50 == pytest.approx(2 / 3) and ours.failures == 1
    out = compare(ours, ref)
    assert out["speedup_p50"] == 10.0 and out["ratio_vlm_calls"] == 10.0 and out["ratio_vlm_images"] == 10.0
    assert out["ours_p50_s"] == 2.0 and out["reference_p50_s"] == 20.0 and out["acc50_delta"] == 0.0


def test_ablation_figures_table_and_chart(tmp_path: Path) -> None:
    records = {name: [_rec(1.0, v, 4, "a"), _rec(1.0, v - 0.3, 4, "b"), _rec(1.0, None, 4, "c"), _rec(1.0, 0.9, 4, "d")]
               for name, v in (("none", 0.5), ("mge", 0.6), ("ste", 0.55), ("full", 0.7))}
    figures = ablation_figures(records)
    assert figures["full_acc50"] == 0.5 and figures["full_acc25"] == 0.75 and figures["none_acc50"] == 0.5
    assert figures["full_miou"] == pytest.approx((0.7 + 0.4 + 0.0 + 0.9) / 4)
    lo, hi = figures["full_acc50_ci95"]
    assert 0.0 <= lo <= 0.5 <= hi <= 1.0 and hi - lo >= 0.25
    assert figures["full_unique_n"] == 4 and figures["full_multiple_n"] == 0
    # full's misses at 0.5: b (IoU 0.4, the target with a poor box) and c (no box)
    assert (figures["full_fail50_poor_extent"], figures["full_fail50_no_box"], figures["full_fail50_wrong_instance"]) \
        == (1, 1, 0)
    table = ablation_table(figures)
    assert [r[:2] for r in table.rows] == [["-", "-"], ["-", "yes"], ["yes", "-"], ["yes", "yes"]]
    assert len(table.columns) == 9 and table.rows[3][5].startswith("50.0 [")
    # query b: full 0.4, none 0.2 (both wrong at 0.5); full 0.7 vs none 0.5 on a: both right -> no win, no loss
    assert figures["full_minus_none_wins"] == 0 and figures["full_minus_none_losses"] == 0
    assert figures["full_minus_none_miou"] == pytest.approx(0.2 * 2 / 4)
    assert table.rows[0][7] == "+0.0 [+0.0, +0.0]" and table.rows[0][8] == "0 / 0" and table.rows[3][7:] == ["", ""]
    write_chart(table, tmp_path / "a.png", ABLATION_METRICS)
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_paired_difference_matches_queries_by_key_and_is_narrower_than_two_separate_intervals() -> None:
    # 40 queries, half right in both rows; row a also gets 4 of the other 20 that b misses, b one that a misses
    a = [_rec(1.0, 0.9 if i < 24 else 0.1, 1, f"q{i}") for i in range(40)]
    b = [_rec(1.0, 0.9 if i < 20 or i == 39 else 0.1, 1, f"q{i}") for i in range(40)]
    diff = paired_difference(a, [*reversed(b), _rec(1.0, 0.9, 1, "only-in-b")], "a_minus_b")
    assert diff["a_minus_b_n"] == 40 and diff["a_minus_b_wins"] == 4 and diff["a_minus_b_losses"] == 1
    assert diff["a_minus_b_acc50"] == pytest.approx(3 / 40)
    lo, hi = diff["a_minus_b_acc50_ci95"]
    assert lo <= 3 / 40 <= hi
    # the rows' own intervals overlap widely; the paired one is narrower than even one row's (the difference of
    # two independent rows would have one ~1.4x wider than a row's: only the 5 discordant queries vary here)
    a_lo, a_hi = bootstrap_ci([float(i < 24) for i in range(40)])
    b_hi = bootstrap_ci([float(i < 20 or i == 39) for i in range(40)])[1]
    assert a_lo < b_hi and hi - lo < a_hi - a_lo
    assert paired_difference(a, a, "same")["same_acc50_ci95"] == [0.0, 0.0]


def test_ablation_figures_do_not_depend_on_the_order_the_jobs_finished_in() -> None:
    # 120 queries, 96 hits: this permutation moves the bootstrap bounds of the unsorted values by one query
    rows = [_rec(1.0, 0.9 if i < 96 else 0.1, 1, f"q{i:03d}") for i in range(120)]
    shuffled = rows[:]
    random.Random(2).shuffle(shuffled)
    hits = [float(r.iou >= 0.5) for r in shuffled]
    assert bootstrap_ci(hits) != bootstrap_ci(sorted(hits, reverse=True))
    assert ablation_figures({"full": shuffled, "mge": rows}) == ablation_figures({"full": rows, "mge": shuffled})


def test_bootstrap_interval_holds_the_rate_and_is_seeded() -> None:
    hits = [1.0] * 8 + [0.0] * 2
    lo, hi = bootstrap_ci(hits)
    assert 0.4 < lo <= 0.8 <= hi <= 1.0 and bootstrap_ci(hits) == (lo, hi)
    assert bootstrap_ci([1.0] * 5) == (1.0, 1.0) and bootstrap_ci([]) == (0.0, 0.0)
    wide, narrow = bootstrap_ci(hits[:5] + hits[-5:]), bootstrap_ci(hits * 10)
    assert narrow[1] - narrow[0] < wide[1] - wide[0]
