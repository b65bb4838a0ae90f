"""Result tables: per-task means with 95% confidence intervals, in the layout of the paper's Table 2."""

from __future__ import annotations

import math

import numpy as np

from jaxworld import episodes
from jaxworld import types as T

# (metric key, column title, digits)
COLUMNS = (
    ("transport_rate", "Comp.", 3),
    ("success", "Succ.", 3),
    ("frames", "Steps", 0),
    ("decisions", "Replan", 1),
    ("messages", "Talk", 1),
    ("invalid_actions", "Invalid", 1),
)


def mean_ci(values) -> tuple[float, float]:
    """Mean and the half-width of its normal-approximation 95% confidence interval."""
    x = np.asarray(values, np.float64)
    if x.size == 0:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), 0.0
    return float(x.mean()), float(1.96 * x.std(ddof=1) / math.sqrt(x.size))


def task_of(ids: list[str]) -> np.ndarray:
    return np.array([T.TASKS[episodes.parse_id(e)[4]] for e in ids])


def summarize(ids: list[str], metrics: dict[str, np.ndarray], columns=COLUMNS) -> dict:
    """{'Food'|'Stuff'|'Total': {metric: {'mean', 'ci95', 'n'}}}."""
    tasks = task_of(ids)
    groups = {"Food": tasks == "food", "Stuff": tasks == "stuff", "Total": np.ones(len(ids), bool)}
    out = {}
    for name, mask in groups.items():
        if not mask.any():
            continue
        out[name] = {}
        for key, _, _ in columns:
            if key in metrics:
                m, ci = mean_ci(np.asarray(metrics[key])[mask])
                out[name][key] = {"mean": m, "ci95": ci, "n": int(mask.sum())}
    return out


def markdown_table(rows: dict[str, dict], columns=COLUMNS) -> str:
    """rows: {row label: summarize(...)}; one line per (row, task group)."""
    present = [c for c in columns if any(c[0] in g for s in rows.values() for g in s.values())]
    head = "| Agents | Task | n | " + " | ".join(title for _, title, _ in present) + " |"
    sep = "|" + "---|" * (3 + len(present))
    lines = [head, sep]
    for label, summary in rows.items():
        for group, stats in summary.items():
            n = next(iter(stats.values()))["n"] if stats else 0
            cells = []
            for key, _, digits in present:
                s = stats.get(key)
                cells.append("-" if s is None else f"{s['mean']:.{digits}f} ± {s['ci95']:.{digits}f}")
            lines.append(f"| {label} | {group} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
