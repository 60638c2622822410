"""Plot helpers: figure sizes for the number of objects, panels laid out with room for
their legends (outside the axes, so a legend never covers data), coinciding curves marked,
titles naming the method and split, saving in PNG, PDF or SVG at a chosen dpi, and the
recall-versus-threshold plot (``recall.png``).

Layout is computed, not searched: panels and legend columns get fixed sizes in inches
(a legend's width measured from its longest label's glyphs), so no ``tight_layout`` pass is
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
    """A report figure (inches) on the Agg canvas, without pyplot's global state.

    No layout engine: the callers place their panels in inches (:func:`panel_grid`,
    ``subplots_adjust``), so no ``tight_layout`` or constrained-layout pass runs per
    figure; :func:`save_figure` trims the margins.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def legend_width(labels, fontsize: float = LEGEND_PT) -> float:
    """Inches a legend of ``labels`` needs: the longest label's width, measured from the
    font's glyph advances (no drawing), plus 4 em for the handle, its gap and the frame's
    padding (matplotlib's defaults: 2 + 0.8 + 2 x (0.4 + 0.5) em, rounded up)."""
    texts = [str(t) for t in labels if str(t)]
    if not texts:
        return 0.0
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextToPath

    measure, font = TextToPath(), FontProperties(size=fontsize)
    widest = max(measure.get_text_width_height_descent(t, font, ismath=False)[0]
                 for t in texts)
    return (widest + 4.0 * fontsize) / 72.0 + 0.05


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


#: Curves closer than this everywhere (percentage points of a 0-100 axis) are drawn as
#: one line: matplotlib's 1.5 pt line on a 2.9 in (209 pt) panel is 0.72 points of the
#: axis wide, so the later curve would hide under the earlier one (ADD and IADD on
#: objects without symmetry; one GT instance of 341 is 0.29 points).
VISUAL_ATOL = 0.5


def mark_coinciding(ax, names: list[str] | None = None,
                    atol: float = VISUAL_ATOL) -> dict[int, tuple[int, float]]:
    """Find curves of ``ax`` that coincide (:func:`coinciding`) and say so in their labels.

    A curve drawn over an earlier one would be invisible: it is redrawn dashed on top,
    and its label gets ``= NAME`` (identical) or ``≈ NAME`` (within ``atol``). ``names``
    are the curves' short names in plotting order (default: the labels up to the first
    " (" or ":").

    Returns
    -------
    {index of the hidden curve: (index of the curve it coincides with, largest gap)}
    """
    lines = [ln for ln in ax.get_lines() if not str(ln.get_label()).startswith("_")]
    if names is None:
        names = [str(ln.get_label()).split(" (")[0].split(":")[0] for ln in lines]
    pairs = coinciding([ln.get_xydata() for ln in lines], atol)
    for j, (i, gap) in pairs.items():
        lines[j].set_linestyle(COINCIDE_DASH)
        lines[j].set_zorder(lines[i].get_zorder() + 0.1)
        lines[j].set_label(coincide_label(str(lines[j].get_label()), names[i], gap))
    return pairs


#: Line style of a curve drawn on top of one it coincides with (the lower shows between).
COINCIDE_DASH = (0, (4, 3))


def coinciding(curves, atol: float = 0.0) -> dict[int, tuple[int, float]]:
    """{j: (i, gap)}: curve j lies within ``atol`` of the earlier curve i at every point
    (``gap``: the largest difference; 0 for identical curves). Curves are arrays of the
    same shape (y values on a common x, or (x, y) rows); NaNs match NaNs only, and a
    curve with no finite point is drawn nowhere and coincides with nothing."""
    data = [np.asarray(c, dtype=np.float64) for c in curves]
    out: dict[int, tuple[int, float]] = {}
    for j, d in enumerate(data):
        if not np.isfinite(d).any():
            continue
        for i in range(j):
            if data[i].shape != d.shape:
                continue
            nan_i, nan_j = np.isnan(data[i]), np.isnan(d)
            if (nan_i != nan_j).any():
                continue
            gap = float(np.max(np.abs(data[i] - d), where=~nan_j, initial=0.0))
            if gap <= atol:
                out[j] = (i, gap)
                break
    return out


#: Gaps (points) up to this are floating-point rounding (two kernels summing in another
#: order), not a difference: such curves are labelled identical.
ROUNDING_GAP = 1e-9


def coincide_label(label: str, other: str, gap: float = 0.0) -> str:
    """``label = other (coincide)`` (identical up to :data:`ROUNDING_GAP`), or ``≈ other
    (coincide within GAP)``."""
    if gap <= ROUNDING_GAP:
        return f"{label} = {other} (coincide)"
    return f"{label} ≈ {other} (coincide within {gap:.2g})"


def step_on_grid(x, y, grid) -> np.ndarray:
    """A step curve drawn ``where="post"`` (y[k] from x[k] on) sampled at ``grid``;
    before the first x its first y. For comparing step curves with different x."""
    k = np.searchsorted(np.asarray(x, dtype=np.float64), grid, side="right") - 1
    return np.asarray(y, dtype=np.float64)[np.clip(k, 0, None)]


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
    import matplotlib

    meta = {"png": None, "pdf": {"CreationDate": None}, "svg": {"Date": None}}[fmt]
    # SVG element ids are random unless salted: a fixed salt makes them a function of
    # the content
    with matplotlib.rc_context({"svg.hashsalt": "u6d-bench"}):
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
    same = coinciding([y for y, _, _ in curves], VISUAL_ATOL)
    labels = [coincide_label(lab, names[same[k][0]], same[k][1]) if k in same else lab
              for k, (_, lab, _) in enumerate(curves)]
    fig, (ax,) = panel_grid(1, legend_width(labels), panel_w=5.0, panel_h=3.4)
    for k, (y, _, ls) in enumerate(curves):
        ax.plot(x, y, label=labels[k], linestyle=COINCIDE_DASH if k in same else ls,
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
