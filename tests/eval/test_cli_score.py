"""`python -m tab_eval score` on reference-format files: tables, then one JSON object on the last line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tab_eval.metrics import bootstrap_ci
from tab_eval.records import ResultRecord
from tab_eval.report import write_chart
from tab_eval.summary import ablation_figures, ablation_table, compare, summarise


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


def _rec(wall: float, iou: float | None, vlm_calls: int) -> ResultRecord:
    box = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
    return ResultRecord(
        scene_id="s", object_id=0, query="q", type="unique", gt_bbox=box, pred_bbox=box if iou is not None else "N/A",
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
    records = {name: [_rec(1.0, v, 4), _rec(1.0, v - 0.3, 4), _rec(1.0, None, 4), _rec(1.0, 0.9, 4)]
               for name, v in (("none", 0.5), ("mge", 0.6), ("ste", 0.55), ("full", 0.7))}
    figures = ablation_figures(records)
    assert figures["full_acc50"] == 0.5 and figures["full_acc25"] == 0.75 and figures["none_acc50"] == 0.5
    assert figures["full_miou"] == pytest.approx((0.7 + 0.4 + 0.0 + 0.9) / 4)
    lo, hi = figures["full_acc50_ci95"]
    assert 0.0 <= lo <= 0.5 <= hi <= 1.0 and hi - lo >= 0.25
    assert figures["full_unique_n"] == 4 and figures["full_multiple_n"] == 0
    table = ablation_table(figures)
    assert [r[:2] for r in table.rows] == [["-", "-"], ["-", "yes"], ["yes", "-"], ["yes", "yes"]]
    assert len(table.columns) == 7 and table.rows[3][5].startswith("50.0 [")
    write_chart(table, tmp_path / "a.png")
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bootstrap_interval_holds_the_rate_and_is_seeded() -> None:
    hits = [1.0] * 8 + [0.0] * 2
    lo, hi = bootstrap_ci(hits)
    assert 0.4 < lo <= 0.8 <= hi <= 1.0 and bootstrap_ci(hits) == (lo, hi)
    assert bootstrap_ci([1.0] * 5) == (1.0, 1.0) and bootstrap_ci([]) == (0.0, 0.0)
    wide, narrow = bootstrap_ci(hits[:5] + hits[-5:]), bootstrap_ci(hits * 10)
    assert narrow[1] - narrow[0] < wide[1] - wide[0]
