"""Pure summaries of result rows for the ablation table and the speed benchmark (no I/O, no services)."""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from tab_eval import metrics
from tab_eval.records import ResultRecord
from tab_eval.scoring import Table

#: The paper's ablation rows (Table 4): (name, STE, MGE).
ABLATION_CONFIGS: tuple[tuple[str, bool, bool], ...] = (
    ("none", False, False),
    ("mge", False, True),
    ("ste", True, False),
    ("full", True, True),
)
#: The ablation table's per-row metrics (the chart's bars); its last two columns compare each row with the full one.
ABLATION_METRICS: tuple[str, ...] = ("unique @0.5", "multiple @0.5", "overall @0.25", "overall @0.5", "mean IoU")


@dataclass(frozen=True)
class RunSummary:
    """Per-query wall-time percentiles, Acc@0.5 with its 95% bootstrap interval, and mean work per query."""

    n: int
    p50_s: float
    p95_s: float
    mean_s: float
    acc25: float
    acc50: float
    acc50_lo: float
    acc50_hi: float
    vlm_calls: float
    vlm_images: float
    vlm_prompt_tokens: float
    vlm_prefilled_tokens: float
    """Prompt tokens the VLM server computed (those it did not reuse from its prefix cache)."""
    vlm_completion_tokens: float
    vision_requests: float
    vision_frames: float
    model_busy_s: float
    critical_path_s: float
    critical_path_rounds: float
    planner_calls: float
    http_retries: float
    parse_retries: float
    failures: int

    def as_dict(self, prefix: str) -> dict[str, float | int]:
        return {f"{prefix}_{k}": (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _acc(row: dict, kind: str, key: str) -> float:
    return float((row.get(kind) or {}).get(key, 0) or 0)


def prefilled_tokens(accounting: dict[str, Any] | None) -> int:
    """The VLM prompt tokens a job's server computed: its prompt tokens less those taken from the prefix cache."""
    row = accounting or {}
    return int(_acc(row, "vlm", "prompt_tokens") - _acc(row, "vlm", "cached_prompt_tokens"))


def job_seconds(record: ResultRecord) -> float:
    """The job's started-to-finished seconds (the client's wall time where the server gave none)."""
    return record.job_s if record.job_s is not None else (record.wall_s or 0.0)


def summarise(records: list[ResultRecord]) -> RunSummary:
    """Wall-time p50/p95 (started to finished) and mean model usage per query."""
    walls = np.array([job_seconds(r) for r in records], dtype=np.float64)
    ious = [r.iou if r.has_box else None for r in records]
    hits50 = [v is not None and metrics.round_iou(v) >= 0.5 for v in ious]
    lo, hi = metrics.bootstrap_ci([float(h) for h in hits50])
    acc = [r.accounting or {} for r in records]

    def mean(values: list[float]) -> float:
        return float(np.mean(values)) if values else 0.0

    def top(key: str) -> float:
        return mean([float(a.get(key, 0) or 0) for a in acc])

    return RunSummary(
        n=len(records),
        p50_s=float(np.percentile(walls, 50)) if len(walls) else 0.0,
        p95_s=float(np.percentile(walls, 95)) if len(walls) else 0.0,
        mean_s=mean(list(walls)),
        acc25=metrics.acc_at(ious, 0.25, rounded=True),
        acc50=metrics.acc_at(ious, 0.5, rounded=True),
        acc50_lo=lo,
        acc50_hi=hi,
        vlm_calls=mean([_acc(a, "vlm", "model_calls") for a in acc]),
        vlm_images=mean([_acc(a, "vlm", "images") for a in acc]),
        vlm_prompt_tokens=mean([_acc(a, "vlm", "prompt_tokens") for a in acc]),
        vlm_prefilled_tokens=mean([float(prefilled_tokens(a)) for a in acc]),
        vlm_completion_tokens=mean([_acc(a, "vlm", "completion_tokens") for a in acc]),
        vision_requests=mean([float(sum(v for k, v in (a.get("requests_by_kind") or {}).items()
                                        if k.startswith("vision.") and k != "vision.marks")) for a in acc]),
        vision_frames=mean([_acc(a, "vision", "frames") - _acc(a, "vision", "cache_hits") for a in acc]),
        model_busy_s=top("model_busy_s"),
        critical_path_s=top("critical_path_s"),
        critical_path_rounds=top("critical_path_rounds"),
        planner_calls=top("planner_calls"),
        http_retries=top("http_retries"),
        parse_retries=top("parse_retries"),
        failures=sum(1 for r in records if not r.has_box),
    )


#: The work ratios reported beside the time ratio (reference / ours: > 1 means we do less).
WORK_RATIOS = ("vlm_calls", "vlm_prompt_tokens", "vlm_prefilled_tokens", "vlm_images", "vision_frames",
               "model_busy_s", "critical_path_s")


def _ratio(a: float, b: float) -> float:
    return round(a / b, 3) if b else float("inf") if a else 1.0


def compare(ours: RunSummary, reference: RunSummary) -> dict[str, Any]:
    """The bench's JSON: both rows' figures, the time ratios and the work ratios (reference / ours)."""
    out: dict[str, Any] = {**ours.as_dict("ours"), **reference.as_dict("reference")}
    out["speedup_p50"] = _ratio(reference.p50_s, ours.p50_s)
    out["speedup_p95"] = _ratio(reference.p95_s, ours.p95_s)
    for key in WORK_RATIOS:
        out[f"ratio_{key}"] = _ratio(getattr(reference, key), getattr(ours, key))
    out["ratio_prompt_tokens"] = out["ratio_vlm_prompt_tokens"]
    out["acc50_delta"] = round(ours.acc50 - reference.acc50, 4)
    out["acc50_ci95"] = {"ours": [round(ours.acc50_lo, 4), round(ours.acc50_hi, 4)],
                         "reference": [round(reference.acc50_lo, 4), round(reference.acc50_hi, 4)]}
    out["acc50_intervals_overlap"] = ours.acc50_hi >= reference.acc50_lo and reference.acc50_hi >= ours.acc50_lo
    return out


def _ious(records: list[ResultRecord]) -> list[float]:
    """Per-query IoU rounded as the paper does, a failure as 0."""
    return [metrics.round_iou(r.iou) if r.has_box else 0.0 for r in records]


def ablation_figures(records_by_config: dict[str, list[ResultRecord]]) -> dict[str, float | int]:
    """Per row: Acc@0.25/0.5 (rounded IoU) and mean IoU with 95% bootstrap intervals, and the full row's split by
    the official unique rule (`type_scanrefer`, else the raw-label rule)."""
    out: dict[str, float | int] = {}
    # in query order, not completion order: a bootstrap interval resamples positions, so a concurrent run's order
    # would otherwise move the bounds from one run of the same answers to the next
    records_by_config = {name: sorted(records, key=ResultRecord.key) for name, records in records_by_config.items()}
    for name, records in records_by_config.items():
        ious = _ious(records)
        out[f"{name}_n"] = len(ious)
        for key, values in (("acc25", [float(v >= 0.25) for v in ious]), ("acc50", [float(v >= 0.5) for v in ious]),
                            ("miou", ious)):
            lo, hi = metrics.bootstrap_ci(values)
            out[f"{name}_{key}"] = round(float(np.mean(values)) if values else 0.0, 4)
            out[f"{name}_{key}_ci95"] = [round(lo, 4), round(hi, 4)]  # type: ignore[assignment]  # the JSON figures hold intervals too
        for split in ("unique", "multiple"):
            sub = [v for r, v in zip(records, ious, strict=True) if (r.type_scanrefer or r.type) == split]
            out[f"{name}_{split}_n"] = len(sub)
            out[f"{name}_{split}_acc50"] = round(float(np.mean([v >= 0.5 for v in sub])) if sub else 0.0, 4)
        # the misses at 0.5 by kind: another object is the Think half's, a poor box of the right one the Build
        # half's, which is all the expansions can change
        misses = Counter(metrics.classify_failure(v if r.has_box else None, 0.5) for r, v in zip(records, ious,
                                                                                                 strict=True))
        for kind in metrics.Failure:
            out[f"{name}_fail50_{kind.value}"] = misses.get(kind, 0)
    if "full" in records_by_config:
        for name, records in records_by_config.items():
            if name != "full":
                out.update(paired_difference(records_by_config["full"], records, f"full_minus_{name}"))
    return out


def paired_difference(a: list[ResultRecord], b: list[ResultRecord], prefix: str) -> dict[str, Any]:
    """Row a minus row b on the queries both answered (matched by query key): the mean per-query difference of
    Acc@0.5 and of IoU with a paired 95% bootstrap interval (queries resampled together, so a query that every row
    gets right or wrong adds no noise, as it does to two separate intervals), and the queries only a gets right at
    0.5 (`wins`) or only b (`losses`). Separate intervals that overlap do not show two rows equal; this one does
    when it holds 0."""
    by_key = {r.key(): iou for r, iou in zip(b, _ious(b), strict=True)}
    pairs = [(iou, by_key[r.key()]) for r, iou in zip(a, _ious(a), strict=True) if r.key() in by_key]
    out: dict[str, Any] = {f"{prefix}_n": len(pairs),
                           f"{prefix}_wins": sum(x >= 0.5 > y for x, y in pairs),
                           f"{prefix}_losses": sum(y >= 0.5 > x for x, y in pairs)}
    for key, diffs in (("acc50", [float(x >= 0.5) - float(y >= 0.5) for x, y in pairs]),
                       ("miou", [x - y for x, y in pairs])):
        lo, hi = metrics.bootstrap_ci(diffs)
        out[f"{prefix}_{key}"] = round(float(np.mean(diffs)) if diffs else 0.0, 4)
        out[f"{prefix}_{key}_ci95"] = [round(lo, 4), round(hi, 4)]
    return out


def ablation_table(figures: dict[str, float | int]) -> Table:
    """The paper's Table 4 shape, one row per configuration, with 95% bootstrap intervals over queries."""
    cols = ["STE", "MGE", *ABLATION_METRICS, "full − row @0.5 [paired]", "wins / losses"]
    table = Table("ablation (Acc %, IoU rounded as in the paper; [95% bootstrap interval over queries]; the last "
                  "two columns: the full row minus this one, paired by query, and the queries only the full row / "
                  "only this row gets right at 0.5)", cols)

    def cell(key: str, signed: bool = False) -> str:
        if key not in figures:
            return ""
        lo, hi = figures[f"{key}_ci95"]  # type: ignore[misc]  # an interval (see ablation_figures)
        fmt = "+.1f" if signed else ".1f"
        return f"{100 * float(figures[key]):{fmt}} [{100 * lo:{fmt}}, {100 * hi:{fmt}}]"

    for name, ste, mge in ABLATION_CONFIGS:
        if f"{name}_n" not in figures:
            continue
        versus = f"full_minus_{name}"
        table.rows.append(["yes" if ste else "-", "yes" if mge else "-",
                           f"{100 * float(figures[f'{name}_unique_acc50']):.1f}",
                           f"{100 * float(figures[f'{name}_multiple_acc50']):.1f}",
                           cell(f"{name}_acc25"), cell(f"{name}_acc50"), cell(f"{name}_miou"),
                           cell(f"{versus}_acc50", signed=True),
                           f"{figures[f'{versus}_wins']} / {figures[f'{versus}_losses']}"
                           if f"{versus}_wins" in figures else ""])
    return table


__all__ = [
    "ABLATION_CONFIGS",
    "ABLATION_METRICS",
    "WORK_RATIOS",
    "RunSummary",
    "ablation_figures",
    "ablation_table",
    "compare",
    "job_seconds",
    "paired_difference",
    "prefilled_tokens",
    "summarise",
]
