"""Learning curves: validation metrics against the optimizer step, read from each run's CSV log."""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

CURVE_METRICS: tuple[str, ...] = ("minFDE1", "minFDE10")
"""The validation columns drawn by default (the paper's most- and best-mode final errors)."""


def read_curve(metrics_csv: str | Path, metrics: Sequence[str] = CURVE_METRICS) -> list[dict[str, float]]:
    """``[{"step": s, "minFDE1": ..., ...}]`` of every validation row of a Lightning ``metrics.csv``.

    Rows without the first metric (training rows) are skipped; steps ascend.
    """
    rows: list[dict[str, float]] = []
    with open(metrics_csv, newline="") as f:
        for row in csv.DictReader(f):
            first = row.get(f"val/{metrics[0]}", "")
            if first in ("", None):
                continue
            point = {"step": float(row["step"])}
            for name in metrics:
                value = row.get(f"val/{name}", "")
                point[name] = float(value) if value not in ("", None) else math.nan
            rows.append(point)
    return sorted(rows, key=lambda r: r["step"])


def write_curves_csv(curves: Mapping[str, list[dict[str, float]]], path: str | Path) -> Path:
    """One CSV with a ``model`` column and the curve points of every model."""
    path = Path(path)
    metrics = sorted({k for pts in curves.values() for p in pts for k in p if k != "step"})
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["model", "step", *metrics])
        for model, points in curves.items():
            for p in points:
                writer.writerow([model, int(p["step"]), *(f"{p.get(m, math.nan):.4f}" for m in metrics)])
    return path


def plot_curves(
    curves: Mapping[str, list[dict[str, float]]],
    path: str | Path,
    metrics: Sequence[str] = CURVE_METRICS,
    references: Mapping[str, Mapping[str, float]] | None = None,
) -> Path:
    """PNG with one panel per metric: every model's validation curve against the step.

    Args:
        curves: Model name -> its :func:`read_curve` points.
        path: Output PNG.
        metrics: Panels.
        references: Optional horizontal lines (e.g. constant velocity): name -> {metric: value}.
    """
    fig = Figure(figsize=(5.0 * len(metrics), 4.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics, strict=True):
        for name, points in curves.items():
            xs = [p["step"] for p in points if math.isfinite(p.get(metric, math.nan))]
            ys = [p[metric] for p in points if math.isfinite(p.get(metric, math.nan))]
            if xs:
                ax.plot(xs, ys, "o-", ms=3, label=name)
        for name, values in (references or {}).items():
            if metric in values:
                ax.axhline(values[metric], ls="--", lw=1, color="0.4", label=name)
        ax.set(xlabel="optimizer step", ylabel=f"val {metric} (m)", title=metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
