"""Accuracy-curve and per-object charts as SVG (or PNG), drawn with matplotlib.

The object-oriented API (``Figure`` + the Agg/SVG canvas) is used instead of pyplot: it
keeps no global state, so web-server threads can draw at the same time. Legends sit
right of their panels, outside the data (constrained layout makes the room), as in the
evaluator's report figures: a legend never covers a curve or a bar.
"""

from __future__ import annotations

import io
import re

from u6d_bench.evaluation.figures import legend_outside
from u6d_bench.leaderboard import scoring

_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _text(s: str, n: int = 40) -> str:
    """User text as literal matplotlib text: no mathtext (``$``), bounded length."""
    s = str(s)[:n]
    return s.replace("\\", "/").replace("$", r"\$")


def _figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")


def _render(fig, fmt: str) -> bytes:
    buf = io.BytesIO()
    if fmt == "png":
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        FigureCanvasAgg(fig).print_png(buf)
    else:
        from matplotlib.backends.backend_svg import FigureCanvasSVG

        FigureCanvasSVG(fig).print_svg(buf, metadata={"Date": None})
        # matplotlib names elements with ids derived from a hash: fine; strip the comment
        # that carries the generator's version, the page does not need it
        return re.sub(rb"<!-- Created with matplotlib.*?-->", b"", buf.getvalue())
    return buf.getvalue()


def curves_chart(series: list[tuple[str, dict, dict | None]], metrics: list[str] | None = None,
                 fmt: str = "svg") -> bytes:
    """:func:`curves_figure` rendered (``fmt`` "svg" or "png")."""
    return _render(curves_figure(series, metrics), fmt)


def curves_figure(series: list[tuple[str, dict, dict | None]],
                  metrics: list[str] | None = None):
    """Accuracy vs threshold, one panel per metric, one line per submission.

    Parameters
    ----------
    series : list of (label, scores dict, curves dict)
        The submissions to draw (one for a submission page, two for a comparison).
    metrics : list of str, optional
        Metric keys (default: the headline metrics present in the first scores).
    """
    if metrics is None:
        metrics = [k for k in scoring.HEADLINE if series and
                   scoring.curve(series[0][2], k) is not None]
    metrics = metrics or ["iadd"]
    fig = _figure(4.4 * len(metrics), 3.0)
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, key in zip(axes, metrics):
        drew = False
        kind = ""
        for i, (label, scores, curves) in enumerate(series):
            c = scoring.curve(curves, key)
            if c is None:
                continue
            auc = scoring.pooled_auc(scoring.metric_entry(scores, key))
            text = _text(label) if auc is None else f"{_text(label)} ({auc:.1f})"
            ax.step(c[0], c[1], where="post", color=_COLORS[i % len(_COLORS)], label=text, lw=1.6)
            drew = True
            kind = (scoring.metric_entry(scores, key) or {}).get("auc_kind", kind)
        ax.set_title(f"{scoring.metric_label(key)}")
        ax.set_xlabel("threshold (m)" if kind == "absolute" else
                      "error / object's threshold" if kind == "relative" else "threshold")
        ax.set_ylim(0, 100)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
        if drew:
            legend_outside(ax, fontsize=7)
        else:
            ax.text(0.5, 0.5, "no curve", ha="center", va="center", transform=ax.transAxes)
    axes[0].set_ylabel("accuracy (%)")
    return fig


def per_object_chart(series: list[tuple[str, dict]], key: str = "iadd",
                     fmt: str = "svg") -> bytes:
    """:func:`per_object_figure` rendered (``fmt`` "svg" or "png")."""
    return _render(per_object_figure(series, key), fmt)


def per_object_figure(series: list[tuple[str, dict]], key: str = "iadd"):
    """Horizontal bars: AUC per object of one metric, one bar group per submission."""
    rows = [scoring.per_object(scores, key) for _, scores in series]
    ids = sorted({r["obj_id"] for rs in rows for r in rs})
    names = {}
    for rs in rows:
        for r in rs:
            names.setdefault(r["obj_id"], r["name"])
    fig = _figure(6.0 + (1.6 if len(series) > 1 else 0.0),
                  max(1.5, 0.28 * len(ids) * max(1, len(series)) + 1.0))
    ax = fig.subplots()
    h = 0.8 / max(1, len(series))
    for j, ((label, _), rs) in enumerate(zip(series, rows)):
        vals = {r["obj_id"]: (r["auc"] or 0.0) for r in rs}
        ys = [i + j * h for i in range(len(ids))]
        ax.barh(ys, [vals.get(o, 0.0) for o in ids], height=h, label=_text(label),
                color=_COLORS[j % len(_COLORS)])
    ax.set_yticks([i + h * (len(series) - 1) / 2 for i in range(len(ids))])
    ax.set_yticklabels([_text(f"{o} {names.get(o, '')}", 30) for o in ids], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel(f"{scoring.metric_label(key)} AUC (%)")
    ax.grid(axis="x", alpha=0.3)
    if len(series) > 1:
        legend_outside(ax, fontsize=7)
    return fig


def visibility_chart(scores: dict, fmt: str = "svg") -> bytes:
    """:func:`visibility_figure` rendered (``fmt`` "svg" or "png")."""
    return _render(visibility_figure(scores), fmt)


def visibility_figure(scores: dict):
    """Accuracy against visible fraction and against distance (the evaluator's error
    analysis, ``scores["analysis"]``); a note where the scores predate it."""
    from u6d_bench.evaluation.analysis import draw_accuracy_vs_visibility

    an = scores.get("analysis") if isinstance(scores, dict) else None
    fig = _figure(11.0, 3.4)
    if an:
        draw_accuracy_vs_visibility(fig, an, axes=fig.subplots(1, 2), legend="outside")
    else:
        fig.text(0.5, 0.5, "no error analysis in these scores (scored by an older version)",
                 ha="center", va="center")
    return fig
