"""Plot helpers: figure sizes for the number of objects, legends outside the panels,
excluded objects marked, and the recall-versus-threshold plot (``recall.png``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from u6d_bench.evaluation.evaluate import Evaluation

#: recall.png: thresholds from 0 to this fraction of the object diameter.
RECALL_MAX_FRACTION = 0.5
#: per_object.png: inches per object group, and the limits of the width.
INCH_PER_BAR = 0.22
MIN_WIDTH, MAX_WIDTH, HEIGHT = 6.0, 24.0, 4.5


def new_figure(width: float, height: float):
    """A report figure (inches) on the Agg canvas, laid out once, when it is saved.

    Constrained layout makes room for every label, title and legend (those outside the
    panels included) in the single draw of ``savefig``: no ``tight_layout`` pass and no
    ``bbox_inches="tight"`` pass per figure, each of which lays out every text again.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def legend_outside(ax, **kw) -> None:
    """A legend right of the panel (never over the curves; the figure's constrained layout
    makes room for it)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                  fontsize="small", **kw)


def per_object_layout(n_objects: int, n_metrics: int) -> tuple[float, float, int]:
    """per_object.png: (width, height) in inches and the number of rows of panels.

    Width grows with the bars (objects x metrics) up to :data:`MAX_WIDTH`; beyond it the
    objects are split over several rows, so labels stay legible and the aspect ratio
    stays below ~4:1 whatever the object count.
    """
    bars = max(1, n_objects) * max(1, n_metrics) + max(1, n_objects)  # bars + gaps
    need = 1.5 + INCH_PER_BAR * bars
    rows = max(1, math.ceil(need / MAX_WIDTH))
    width = min(MAX_WIDTH, max(MIN_WIDTH, need / rows + 1.5))
    return width, HEIGHT * rows, rows


def per_object_values(evaluation: Evaluation) -> tuple[list[int], dict[str, np.ndarray], dict]:
    """Objects, AUC per metric and object (NaN = excluded), and per metric the excluded ids.

    An object excluded from a metric (ACPD on a continuous symmetry) is NaN here and drawn
    as a hatched "n/a" bar; a zero AUC is a real (empty) bar at 0.
    """
    metrics = list(evaluation.aucs)
    objs = sorted(int(k) for k in evaluation.scores["per_object"])
    vals, excluded = {}, {}
    for m in metrics:
        per = evaluation.aucs[m].per_object
        vals[m] = np.array([per.get(o, np.nan) for o in objs], dtype=np.float64)
        ex = evaluation.scores["metrics"].get(m, {}).get("objects_excluded", {})
        excluded[m] = sorted(int(o) for o in ex)
    return objs, vals, excluded


def plot_recall(evaluations: Mapping[str, Evaluation], path) -> Path:
    """Recall (percent) versus threshold as a fraction of the object diameter.

    One curve per metric in metres (and ADD(-S), the LINEMOD convention), per evaluation
    (label -> Evaluation); the 0.1 x diameter threshold is marked.
    """
    from u6d_bench.evaluation.stats import (
        ADD_OR_ADD_S,
        add_or_add_s_errors,
        gt_diameters,
        recall_curve,
    )

    x = np.linspace(0.0, RECALL_MAX_FRACTION, 201)
    fig = new_figure(7.5, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    for label, ev in evaluations.items():
        s, err = ev.scores, ev.errors
        diam = gt_diameters(s, err["obj_id"].to_numpy())
        series = {n: err[f"{e['key']}_m"].to_numpy() for n, e in s["metrics"].items()
                  if e["unit"] == "m"}
        comb = add_or_add_s_errors(s, err)
        if comb is not None:
            series[ADD_OR_ADD_S] = comb
        for name, e in series.items():
            y = recall_curve(e, diam, x)
            at = s.get("add_or_add_s", {}) if name == ADD_OR_ADD_S else s["metrics"][name]
            r = at.get("recall_0.1d")
            tag = f"{label}: " if label else ""
            ax.plot(x, y, label=f"{tag}{name} ({'-' if r is None else f'{r:.1f}'} at 0.1 d)",
                    linestyle="--" if name == ADD_OR_ADD_S else "-")
    ax.axvline(0.1, color="grey", linewidth=0.8, linestyle=":")
    ax.set_xlabel("threshold (fraction of the object diameter)")
    ax.set_ylabel("recall (%)")
    ax.set_xlim(0, RECALL_MAX_FRACTION)
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    fig.savefig(path, dpi=90)
    return Path(path)
