"""Plot helpers: figure sizes for the number of objects, panels laid out with room for
their legends (outside the axes, so a legend never covers data), coinciding curves marked,
titles naming the method and split, saving in PNG, PDF or SVG at a chosen dpi, and the
recall-versus-threshold plot (``recall.png``).

Layout is computed, not searched: panels and legend columns get fixed sizes in inches
(a legend's width estimated from its longest label), so no ``tight_layout`` pass is
drawn per figure; ``bbox_inches="tight"`` at save trims the margins."""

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


#: Figure files: the formats of --figure-format, and the default resolution (dpi) of PNGs.
FIGURE_FORMATS = ("png", "pdf", "svg")
DEFAULT_DPI = 150
#: Panel layout (inches): panel size, margins left (y label) / bottom (x label) / top
#: (titles), the gap right of a panel before its legend, and the legend font size (pt).
PANEL_W, PANEL_H = 3.8, 2.9
LEFT, BOTTOM, TOP, LEGEND_GAP = 0.75, 0.65, 0.4, 0.12
LEGEND_PT = 8.0


def new_figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def legend_width(labels, fontsize: float = LEGEND_PT) -> float:
    """Inches a legend of ``labels`` needs (handle, padding, the longest label at ~0.6 em
    per character: generous for DejaVu Sans)."""
    longest = max((len(str(t)) for t in labels), default=0)
    return 0.0 if not longest else 0.7 + 0.52 * fontsize / 72.0 * longest


def panel_grid(n_panels: int, legend_in: float = 0.0, cols: int | None = None,
               panel_w: float = PANEL_W, panel_h: float = PANEL_H, right_in: float = 0.0):
    """A figure of ``n_panels`` axes placed in inches, each with ``legend_in`` inches right
    of it for its legend (and ``right_in`` for a right-hand axis label): nothing overlaps
    by construction, and no layout pass is needed.

    Returns
    -------
    (Figure, list of Axes)
    """
    n = max(1, n_panels)
    cols = cols or (2 if n == 4 else min(n, 3))
    rows = math.ceil(n / cols)
    cell_w = LEFT + panel_w + right_in + (LEGEND_GAP + legend_in if legend_in else 0.2)
    cell_h = BOTTOM + panel_h + 0.45  # 0.45: the panel's own title
    W, H = cols * cell_w, rows * cell_h + TOP
    fig = new_figure(W, H)
    axes = []
    for i in range(n):
        r, c = divmod(i, cols)
        x0 = c * cell_w + LEFT
        y0 = H - TOP - (r + 1) * cell_h + BOTTOM
        axes.append(fig.add_axes((x0 / W, y0 / H, panel_w / W, panel_h / H)))
    return fig, axes


def legend_outside(ax, **kw) -> None:
    """A legend right of the panel (never over the curves); save with bbox_inches="tight"."""
    if ax.get_legend_handles_labels()[0]:
        kw.setdefault("fontsize", LEGEND_PT)
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kw)


def mark_coinciding(ax, names: list[str] | None = None) -> list[tuple[str, str]]:
    """Find curves of ``ax`` that coincide (same points) and say so in their labels.

    A curve drawn exactly over an earlier one (IADD equal to ACPD on a split without
    symmetric objects) would be invisible: it is redrawn dashed on top, and its label
    gets ``= NAME`` (the earlier curve's name). ``names`` are the curves' short names in
    plotting order (default: the labels up to the first " (" or ":").

    Returns
    -------
    list of (hidden name, the name of the curve it coincides with)
    """
    lines = [ln for ln in ax.get_lines() if not str(ln.get_label()).startswith("_")]
    if names is None:
        names = [str(ln.get_label()).split(" (")[0].split(":")[0] for ln in lines]
    pairs = coinciding([ln.get_xydata() for ln in lines])
    for j, i in pairs.items():
        lines[j].set_linestyle((0, (4, 3)))
        lines[j].set_zorder(lines[i].get_zorder() + 0.1)
        lines[j].set_label(coincide_label(str(lines[j].get_label()), names[i]))
    return [(names[j], names[i]) for j, i in pairs.items()]


def coinciding(curves) -> dict[int, int]:
    """{j: i}: curve j has the same points as the earlier curve i (NaNs equal; a curve
    with no finite point is drawn nowhere and coincides with nothing)."""
    data = [np.asarray(c, dtype=np.float64) for c in curves]
    out = {}
    for j in range(len(data)):
        if not np.isfinite(data[j]).all(axis=-1).any() if data[j].ndim > 1 else \
                not np.isfinite(data[j]).any():
            continue
        for i in range(j):
            if data[i].shape == data[j].shape and np.allclose(
                    data[i], data[j], rtol=0, atol=1e-9, equal_nan=True):
                out[j] = i
                break
    return out


def coincide_label(label: str, other: str) -> str:
    return f"{label} = {other} (coincide)"


def figure_title(fig, method: str, split: str, what: str = "") -> None:
    """The figure's title: what it shows, the method (or methods) and the split."""
    head = f"{what}: " if what else ""
    fig.suptitle(f"{head}{method} on {split}" if method else f"{head}{split}",
                 fontsize="medium", y=1.0 - 0.12 / fig.get_figheight(), va="top")


def save_figure(fig, path, dpi: int = DEFAULT_DPI) -> Path:
    """Save in the format of the path's suffix (png, pdf, svg), trimmed to the drawn
    content; PDF and SVG without a creation date, so the same run writes the same file."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FIGURE_FORMATS:
        from u6d_bench.errors import U6DError

        raise U6DError(f"cannot write a figure as {fmt!r} ({path})",
                       hint=f"use one of {', '.join(FIGURE_FORMATS)}.")
    meta = {"png": None, "pdf": {"CreationDate": None}, "svg": {"Date": None}}[fmt]
    fig.savefig(path, dpi=dpi, bbox_inches="tight", metadata=meta)
    return path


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


def plot_recall(evaluations: Mapping[str, Evaluation], path, dpi: int = DEFAULT_DPI,
                title: str = "") -> Path:
    """recall.png (or .pdf, .svg): :func:`recall_figure` saved."""
    return save_figure(recall_figure(evaluations, title), path, dpi)


def recall_figure(evaluations: Mapping[str, Evaluation], title: str = ""):
    """Recall (percent) versus threshold as a fraction of the object diameter.

    One curve per metric in metres (and ADD(-S), the LINEMOD convention), per evaluation
    (label -> Evaluation); the 0.1 x diameter threshold is marked; coinciding curves are
    marked (:func:`mark_coinciding`). ``title``: the method(s); the split is added.
    """
    from u6d_bench.evaluation.stats import (
        ADD_OR_ADD_S,
        add_or_add_s_errors,
        gt_diameters,
        recall_curve,
    )

    x = np.linspace(0.0, RECALL_MAX_FRACTION, 201)
    curves, names = [], []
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
            curves.append((y, f"{tag}{name} ({'-' if r is None else f'{r:.1f}'} at 0.1 d)",
                           "--" if name == ADD_OR_ADD_S else "-"))
            names.append(f"{tag}{name}")
    same = coinciding([y for y, _, _ in curves])
    labels = [coincide_label(lab, names[same[k]]) if k in same else lab
              for k, (_, lab, _) in enumerate(curves)]
    fig, (ax,) = panel_grid(1, legend_width(labels), panel_w=5.0, panel_h=3.4)
    for k, (y, lab, ls) in enumerate(curves):
        ax.plot(x, y, label=labels[k], linestyle=(0, (4, 3)) if k in same else ls,
                zorder=2.1 if k in same else 2)
    ax.axvline(0.1, color="grey", linewidth=0.8, linestyle=":")
    ax.set_xlabel("error threshold / object diameter")
    ax.set_ylabel("recall (% of GT with error < threshold)")
    ax.set_xlim(0, RECALL_MAX_FRACTION)
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    split = next(iter(evaluations.values())).scores["bundle"]["split"] if evaluations else ""
    figure_title(fig, title, split, "recall vs threshold")
    return fig
