"""Summary plots of a sweep (matplotlib, Agg backend: files only, no display needed).

`summary.png`: one panel per numeric metric against the first swept parameter (or the run
index when nothing is swept), crashed runs as red crosses, a line through the mean over the
non-crashed runs at each parameter value. `param_<NAME>.png`: the same panels
against each swept parameter. Text-valued parameters (airframe) are placed at category indexes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from gcs.sweep.flight import RunResult
from gcs.sweep.metrics import METRIC_NAMES

PLOTTED = tuple(m for m in METRIC_NAMES if m not in ("crash", "crash_reason"))


def _axis(results: Sequence[RunResult], param: str | None) -> tuple[list[float], list[str]]:
    """x values per run and, for text parameters, the category labels."""
    if param is None:
        return [float(r.run_id) for r in results], []
    values = [dict(r.params).get(param) for r in results]
    if all(isinstance(v, int | float) for v in values):
        return [float(v) for v in values], []  # type: ignore[arg-type]
    labels = sorted({str(v) for v in values})
    return [float(labels.index(str(v))) for v in values], labels


def _means(x: list[float], y: list[float]) -> list[tuple[float, float]]:
    """Mean of the finite y values at each distinct x (the seeds of one point), sorted by x."""
    groups: dict[float, list[float]] = {}
    for a, b in zip(x, y, strict=True):
        if math.isfinite(b):
            groups.setdefault(a, []).append(b)
    return [(a, sum(v) / len(v)) for a, v in sorted(groups.items())]


def plot_metrics(
    results: Sequence[RunResult], param: str | None, path: str | Path, title: str = ""
) -> Path:
    """One figure: every plotted metric against `param` (None: run index); saved to `path`."""
    x, labels = _axis(results, param)
    ncol = 3
    nrow = math.ceil(len(PLOTTED) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.8 * nrow), squeeze=False)
    crashed = [bool(r.metrics.get("crash")) for r in results]
    for ax, metric in zip(axes.flat, PLOTTED, strict=False):
        y = [float(r.metrics.get(metric, math.nan)) for r in results]
        ok_x = [a for a, c in zip(x, crashed, strict=True) if not c]
        ok_y = [b for b, c in zip(y, crashed, strict=True) if not c]
        bad_x = [a for a, c in zip(x, crashed, strict=True) if c]
        bad_y = [b for b, c in zip(y, crashed, strict=True) if c]
        ax.plot(ok_x, ok_y, "o", ms=4, color="tab:blue", label="flown")
        means = _means(ok_x, ok_y)
        if len(means) > 1:
            ax.plot(*zip(*means, strict=True), "-", lw=1, color="tab:blue", alpha=0.6)
        if bad_x:
            ax.plot(bad_x, bad_y, "x", ms=6, color="tab:red", label="crash")
        ax.set_title(metric, fontsize=9)
        ax.set_xlabel(param or "run", fontsize=8)
        ax.tick_params(labelsize=7)
        if labels:
            ax.set_xticks(range(len(labels)), labels, fontsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(PLOTTED) :]:
        ax.axis("off")
    n_crash = sum(crashed)
    fig.suptitle(f"{title}  ({len(results)} runs, {n_crash} crashed)".strip(), fontsize=11)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def write_plots(
    results: Sequence[RunResult], swept: Sequence[str], out_dir: str | Path, title: str = ""
) -> list[Path]:
    """summary.png plus param_<NAME>.png per swept parameter in `out_dir`; returns the paths."""
    out = Path(out_dir)
    first = swept[0] if swept else None
    paths = [plot_metrics(results, first, out / "summary.png", title)]
    for name in swept:
        paths.append(plot_metrics(results, name, out / f"param_{name}.png", title))
    return paths
