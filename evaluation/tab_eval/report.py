"""Rendering of `Table`s: rich for the terminal, Markdown and a PNG bar chart for var/reports/."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure
from rich.table import Table as RichTable

from tab_eval.scoring import Table


def to_rich(table: Table) -> RichTable:
    out = RichTable(title=table.title, title_justify="left")
    for i, col in enumerate(table.columns):
        out.add_column(col, justify="left" if i == 0 else "right")
    for row in table.rows:
        out.add_row(*row)
    return out


def to_markdown(table: Table) -> str:
    lines = [f"**{table.title}**", "", "| " + " | ".join(table.columns) + " |"]
    lines.append("|" + "|".join("---" for _ in table.columns) + "|")
    lines += ["| " + " | ".join(row) + " |" for row in table.rows]
    return "\n".join(lines) + "\n"


def write_chart(table: Table, path: Path, columns: Sequence[str] | None = None) -> None:
    """Grouped bars: one group per configuration, one bar per split x threshold (`columns`, default every column
    after the two switches; each cell starts with a percentage)."""
    fig = Figure(figsize=(9, 4.2), dpi=120)  # the object API renders with Agg, no pyplot state
    ax = fig.subplots()
    metric_cols = list(columns or table.columns[2:])
    width = 0.8 / len(metric_cols)
    for j, col in enumerate(metric_cols):
        k = table.columns.index(col)
        values = [float(row[k].split()[0]) for row in table.rows]
        xs = [i + (j - (len(metric_cols) - 1) / 2) * width for i in range(len(table.rows))]
        ax.bar(xs, values, width, label=col)
    ax.set_xticks(range(len(table.rows)), [f"STE {r[0]} / MGE {r[1]}" for r in table.rows])
    ax.set_ylabel("accuracy (%)")
    ax.set_ylim(0, 100)
    ax.set_title("TAB ablation on noisy synthetic scenes")
    ax.legend(ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


__all__ = ["to_markdown", "to_rich", "write_chart"]
