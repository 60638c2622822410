"""Reports of an evaluation: scores.json, errors.csv, curves.png, per_object.png, tables.

Several result files side by side (:func:`write_comparison`): one table, overlaid curves,
and every file's scores in comparison.json.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from u6d_bench.files import atomic_write, make_dir

if TYPE_CHECKING:
    from u6d_bench.evaluation.evaluate import Evaluation


def plain_json(o, *, path=str):
    """``o`` as plain JSON data: dicts (str keys), lists, Python numbers, inf/NaN -> None.

    numpy scalars and arrays become Python numbers and lists, a Path becomes
    ``path(p)`` (the leaderboard stores ``Path.name`` only: no server paths); any other
    type is left for ``json.dumps`` to refuse. :func:`scores_json` and the leaderboard
    worker encode with it, so that a score means the same in a file and in the database.
    """
    if isinstance(o, dict):
        return {str(k): plain_json(v, path=path) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [plain_json(v, path=path) for v in o]
    if isinstance(o, np.ndarray):
        return plain_json(o.tolist(), path=path)
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, Path):
        return path(o)
    return o


def scores_json(scores: dict) -> str:
    """``scores`` as strict, stable JSON text (keys in insertion order)."""
    return json.dumps(plain_json(scores), indent=1, allow_nan=False) + "\n"


def _out_dir(out_dir) -> Path:
    return make_dir(out_dir, hint="choose another --out.")


def errors_csv(evaluation) -> str:
    """The errors table as CSV: ids, name, each metric in mm (px, deg), matched lines."""
    df = evaluation.errors
    cols = [c for c in df.columns if not c.endswith("_m")]
    return df[cols].to_csv(index=False, float_format="%.6g", na_rep="nan")


#: Figures write_report may write (stem), in any of FIGURE_FORMATS, and tables (stem).
REPORT_FIGURES = ("curves", "per_object", "recall", "accuracy_vs_visibility", "bop19")
REPORT_TABLES = ("table", "per_object_table")
COMPARISON_FIGURES = ("comparison_curves", "comparison_recall", "comparison_bop19")
COMPARISON_TABLES = ("comparison_table",)


def _outputs(figures, tables) -> tuple[str, ...]:
    from u6d_bench.evaluation.figures import FIGURE_FORMATS
    from u6d_bench.evaluation.tables import TABLE_FORMATS

    return (tuple(f"{f}.{x}" for f in figures for x in FIGURE_FORMATS)
            + tuple(f"{t}.{x}" for t in tables for x in TABLE_FORMATS.values()))


#: Every file write_report may write: a rerun removes those it does not write this time.
REPORT_FILES = ("scores.json", "errors.csv") + _outputs(REPORT_FIGURES, REPORT_TABLES)


def _remove_stale(out: Path, names, written: set, removed: list | None) -> None:
    for name in names:
        stale = out / name
        if name not in written and stale.is_file():
            stale.unlink()
            if removed is not None:
                removed.append(stale)


def default_label(scores: dict) -> str:
    """The method's name from the scored file's name (:func:`compare.short_labels`)."""
    from u6d_bench.evaluation.compare import short_labels

    path = (scores.get("results") or {}).get("path")
    return short_labels([path])[0] if path else ""


def write_report(evaluation: Evaluation, out_dir, plots: bool = True,
                 removed: list | None = None, *, figure_format: str = "png",
                 dpi: int | None = None, table: str | None = None,
                 label: str | None = None) -> dict[str, Path]:
    """Write scores.json, errors.csv and (``plots``) curves, per_object, recall,
    accuracy_vs_visibility and bop19 figures; with ``table`` (latex, markdown, csv) the
    headline and per-object tables (table.tex, per_object_table.tex, ...).

    ``figure_format`` png, pdf or svg; ``dpi`` (default
    :data:`~u6d_bench.evaluation.figures.DEFAULT_DPI`) for PNGs (and images inside PDFs);
    ``label`` names the method in figure titles and tables (default: from the file name).
    Report files of an earlier run that this run does not write (plots after
    ``plots=False``, another format) are deleted, so a folder never mixes two runs; their
    paths are appended to ``removed`` when given.

    Returns
    -------
    dict name -> Path
    """
    from u6d_bench.evaluation.figures import DEFAULT_DPI, save_figure

    dpi = DEFAULT_DPI if dpi is None else int(dpi)
    ext = _figure_ext(figure_format)
    out = _out_dir(out_dir)
    scores = evaluation.scores
    label = default_label(scores) if label is None else label
    paths = {"scores": out / "scores.json", "errors": out / "errors.csv"}
    atomic_write(paths["scores"], scores_json(scores).encode())
    atomic_write(paths["errors"], errors_csv(evaluation).encode())
    if table is not None:
        paths.update(write_tables({label: scores}, out, table))
    if plots and evaluation.aucs:
        from u6d_bench.evaluation.figures import plot_recall

        paths["curves"] = save_figure(curves_figure({"": evaluation}, label),
                                      out / f"curves.{ext}", dpi)
        paths["per_object"] = save_figure(per_object_figure(evaluation, label),
                                          out / f"per_object.{ext}", dpi)
        if any(e["unit"] == "m" for e in scores["metrics"].values()):
            paths["recall"] = plot_recall({"": evaluation}, out / f"recall.{ext}", dpi,
                                          title=label)
    if plots and "analysis" in scores:
        from u6d_bench.evaluation.analysis import accuracy_vs_visibility_figure

        paths["accuracy_vs_visibility"] = save_figure(
            accuracy_vs_visibility_figure(scores, label),
            out / f"accuracy_vs_visibility.{ext}", dpi)
    if plots and (scores.get("bop19") or {}).get("per_error"):
        paths["bop19_recalls"] = save_figure(bop19_figure({"": scores}, label),
                                             out / f"bop19.{ext}", dpi)
    _remove_stale(out, REPORT_FILES, {p.name for p in paths.values()}, removed)
    return paths


def _figure_ext(figure_format: str) -> str:
    from u6d_bench.errors import U6DError
    from u6d_bench.evaluation.figures import FIGURE_FORMATS

    ext = str(figure_format).lower()
    if ext not in FIGURE_FORMATS:
        raise U6DError(f"unknown figure format {figure_format!r}",
                       hint=f"use one of {', '.join(FIGURE_FORMATS)}.")
    return ext


def write_tables(all_scores: Mapping[str, dict], out: Path, fmt: str,
                 per_object: bool = True, stem: str = "table") -> dict[str, Path]:
    """``<stem>.<ext>`` (the headline table; several files: side by side) and, per file,
    per_object_table.<ext> in ``out`` (one file) in ``fmt`` (latex, markdown, csv)."""
    from u6d_bench.errors import U6DError
    from u6d_bench.evaluation.tables import TABLE_FORMATS, headline_table, per_object_table

    if fmt not in TABLE_FORMATS:
        raise U6DError(f"unknown table format {fmt!r}",
                       hint=f"use one of {', '.join(TABLE_FORMATS)}.")
    ext = TABLE_FORMATS[fmt]
    paths = {stem: Path(out) / f"{stem}.{ext}"}
    atomic_write(paths[stem], headline_table(all_scores, fmt).encode())
    if per_object and len(all_scores) == 1:
        (label, scores), = all_scores.items()
        paths["per_object_table"] = Path(out) / f"per_object_table.{ext}"
        atomic_write(paths["per_object_table"], per_object_table(scores, label, fmt).encode())
    return paths


def _threshold_label(kind: str, options: dict) -> str:
    """The x axis of an accuracy curve, naming the threshold."""
    if kind == "relative":
        what = str(options.get("auc_threshold", "box_diagonal")).replace("_", " ")
        return f"error / ({options.get('auc_factor', 0.5):g} × {what})"
    return "error threshold (m), VOCap"


def _split_of(evaluations) -> str:
    first = next(iter(evaluations.values()), None)
    if first is None:
        return ""
    sc = first if isinstance(first, dict) else first.scores
    return sc["bundle"]["split"]


def plot_curves(evaluations: Mapping[str, Evaluation], path, dpi: int | None = None,
                title: str = "") -> Path:
    """:func:`curves_figure` saved (format from the suffix)."""
    from u6d_bench.evaluation.figures import DEFAULT_DPI, save_figure

    return save_figure(curves_figure(evaluations, title), path, dpi or DEFAULT_DPI)


def curves_figure(evaluations: Mapping[str, Evaluation], title: str = ""):
    """Accuracy vs threshold per metric; several evaluations overlaid (label -> Evaluation).
    Curves that coincide are marked; ``title``: the method(s) (the split is added)."""
    from u6d_bench.evaluation.figures import (
        COINCIDE_DASH,
        VISUAL_ATOL,
        coincide_label,
        coinciding,
        figure_title,
        legend_outside,
        legend_width,
        panel_grid,
        step_on_grid,
    )

    metrics = list(dict.fromkeys(m for ev in evaluations.values() for m in ev.aucs))
    panels = []
    for m in metrics:
        curves = []
        for label, ev in evaluations.items():
            res = ev.aucs.get(m)
            if res is not None:
                name = f"{label}: " if label else ""
                curves.append((label or m, res, f"{name}AUC {res.pooled:.2f}"))
        # step curves of different files have different x: compare them on one grid
        grid = np.linspace(0.0, curves[0][1].max_threshold if curves else 1.0, 1001)
        same = coinciding([step_on_grid(r.curve_x, r.curve_y, grid) for _, r, _ in curves],
                          VISUAL_ATOL)
        labels = [coincide_label(t, curves[same[k][0]][0], same[k][1]) if k in same else t
                  for k, (_, _, t) in enumerate(curves)]
        panels.append((m, curves, labels, same))
    legend_in = legend_width([t for _, _, labels, _ in panels for t in labels])
    fig, axes = panel_grid(max(1, len(metrics)), legend_in)
    first = next(iter(evaluations.values()), None)
    for ax, (m, curves, labels, same) in zip(axes, panels):
        for k, (_, res, _) in enumerate(curves):
            ax.step(res.curve_x, res.curve_y, where="post", label=labels[k],
                    linestyle=COINCIDE_DASH if k in same else "-",
                    zorder=2.1 if k in same else 2)
        ref = curves[0][1]
        ax.set_xlabel(_threshold_label(ref.kind, first.scores["options"] if first else {}))
        ax.set_ylabel("accuracy (% of GT)")
        ax.set_ylim(0, 100)
        ax.set_xlim(0, ref.max_threshold)
        ax.set_title(f"{m} accuracy", fontsize="medium")
        ax.grid(alpha=0.3)
        legend_outside(ax)
    figure_title(fig, title, _split_of(evaluations), "accuracy vs threshold")
    return fig


def plot_per_object(evaluation: Evaluation, path, dpi: int | None = None,
                    title: str = "") -> Path:
    """:func:`per_object_figure` saved (format from the suffix)."""
    from u6d_bench.evaluation.figures import DEFAULT_DPI, save_figure

    return save_figure(per_object_figure(evaluation, title), path, dpi or DEFAULT_DPI)


#: Height (percent) of the hatched "n/a" marker of an excluded object: low, so that it
#: never reads as a score.
NA_HEIGHT = 4.0


def per_object_figure(evaluation: Evaluation, title: str = ""):
    """AUC per object (bars grouped by object, one colour per metric), sized for the number
    of objects (several rows of panels for many); an object excluded from a metric is a
    short hatched grey "n/a" marker at the base (not a bar: it has no score), unlike a zero
    AUC (no bar)."""
    from u6d_bench.evaluation.figures import (
        figure_title,
        legend_outside,
        new_figure,
        per_object_layout,
        per_object_values,
    )

    objs, vals, _ = per_object_values(evaluation)
    metrics = list(vals)
    names = {int(k): v.get("name", "") for k, v in evaluation.scores["per_object"].items()}
    width, height, n_rows = per_object_layout(len(objs), len(metrics))
    fig = new_figure(width, height)
    fig.subplots_adjust(left=0.9 / width, right=1 - 0.2 / width, top=1 - 0.7 / height,
                        bottom=1.3 / height, hspace=1.4 / HEIGHT_PER_ROW)
    per_row = max(1, math.ceil(len(objs) / n_rows))
    w = 0.8 / max(1, len(metrics))
    colours = [f"C{i}" for i in range(len(metrics))]
    na_metric = next((j for j, mm in enumerate(metrics) if np.isnan(vals[mm]).any()), None)
    for r in range(n_rows):
        ax = fig.add_subplot(n_rows, 1, r + 1)
        idx = np.arange(r * per_row, min(len(objs), (r + 1) * per_row))
        x = np.arange(len(idx))
        for i, m in enumerate(metrics):
            v = vals[m][idx]
            pos = x + i * w - 0.4 + w / 2
            ax.bar(pos, np.nan_to_num(v), width=w, color=colours[i],
                   label=m if r == 0 else None)
            na = np.isnan(v)
            if na.any():
                ax.bar(pos[na], NA_HEIGHT, width=w, color="none", edgecolor="0.5",
                       hatch="////", gid="n/a",
                       label="n/a (object excluded)" if r == 0 and i == na_metric else None)
                for p in pos[na]:
                    ax.text(p, NA_HEIGHT + 1.0, "n/a", rotation=90, ha="center",
                            va="bottom", fontsize="x-small", color="0.35")
        ax.set_xticks(x, [f"{objs[i]} {names.get(objs[i], '')}".strip() for i in idx],
                      rotation=45, ha="right")
        ax.set_xlim(-0.6, max(per_row, 1) - 0.4)
        ax.set_ylabel("AUC (%)")
        ax.set_ylim(0, 100)
        ax.grid(axis="y", alpha=0.3)
        if r == 0:
            legend_outside(ax)
    figure_title(fig, title, evaluation.scores["bundle"]["split"], "AUC per object")
    return fig


#: per_object_figure: inches per row of panels (figures.HEIGHT).
HEIGHT_PER_ROW = 4.5


def _fmt(v, nd=2) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def _err(v, unit: str | None, nd: int = 1) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


#: The BOP figures shown (scores.json entry, key, label); values are fractions, as the toolkit's.
def format_table(scores: dict) -> str:
    """A compact terminal table of one scores dict (fits 100 columns).

    Per metric: pooled AUC, mean of per-object AUCs (``*``: over fewer objects than the
    split has, see the notes), recall at 0.1 x diameter, error median / mean / quartiles
    of the matched instances and the share of instances under 2 / 5 / 10 mm (px, deg).

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    >>> bundle = toy_bundle()  # a 10 cm cube in 2 images
    >>> estimates = toy_estimates()  # image 0 only, 1 cm off
    >>> from u6d_bench.evaluation import evaluate
    >>> print(format_table(evaluate(bundle, estimates, metrics=["ADD"]).scores))
    ... # doctest: +NORMALIZE_WHITESPACE
    metric   AUC pooled  mean/obj  <0.1d  median  mean      q1-q3  <2/5/10 (%)  unit
    --------------------------------------------------------------------------------
    ADD           44.23     44.23   50.0    10.0  10.0  10.0-10.0        0/0/0  mm
    ADD(-S)                         50.0
    GT 2 | matched 1 | missing 1 | extra 0 | AUC relative (0.5 x box_diagonal) | split toy
    % of GT: AUC, <0.1d (error < 0.1 x diameter), <2/5/10; median, mean, q1-q3: matched errors
    ADD(-S): ADD for asymmetric objects, ADD-S for symmetric ones (LINEMOD)
    """
    n_obj = len(scores["per_object"])
    rows = [("metric", "AUC pooled", "mean/obj", "<0.1d", "median", "mean", "q1-q3",
             "<2/5/10 (%)", "unit")]
    notes = []
    for name, e in scores["metrics"].items():
        st = e.get("error_stats") or {}
        used = len(e.get("per_object") or {})
        fewer = e.get("auc_mean_per_object") is not None and used < n_obj
        mean_obj = _fmt(e.get("auc_mean_per_object")) + ("*" if fewer else "")
        if fewer:
            ex = e.get("objects_excluded") or {}
            why = f" ({', '.join(ex)} excluded: no finite symmetry group)" if ex else ""
            notes.append(f"* {name}: mean/obj over {used} of {n_obj} objects{why}")
        shares = st.get("share_under") or {}
        share = "/".join("-" if v is None else f"{v:.0f}" for v in shares.values())
        q = (f"{_err(st.get('q1'), st.get('unit'))}-{_err(st.get('q3'), st.get('unit'))}"
             if st.get("q1") is not None else "-")
        rows.append((name, _fmt(e.get("auc_pooled")), mean_obj, _fmt(e.get("recall_0.1d"), 1),
                     _err(st.get("median"), ""), _err(st.get("mean"), ""), q, share or "-",
                     st.get("unit", e["unit"])))
    adds = scores.get("add_or_add_s") or {}
    if adds.get("recall_0.1d") is not None:
        rows.append(("ADD(-S)", "", "", _fmt(adds["recall_0.1d"], 1), "", "", "", "", ""))
    from u6d_bench.evaluation.compare import bop_rows

    for label, value in bop_rows({"": scores}):
        rows.append((label, value, "", "", "", "", "", "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i in (0, 8) else c.rjust(w) for i, (c, w) in
                       enumerate(zip(r, widths))).rstrip() for r in rows]
    c = scores["counts"]
    o = scores["options"]
    thr = (f"relative ({o['auc_factor']:g} x {o['auc_threshold']})" if o["auc"] == "relative"
           else f"absolute (VOCap, max {o['max_threshold_m']:g} m)")
    lines.insert(1, "-" * max(len(line) for line in lines))
    lines.append(f"GT {c['gt']} | matched {c['matched']} | missing {c['missing']} | "
                 f"extra {c['extra']} | AUC {thr} | split {scores['bundle']['split']}")
    lines.append("% of GT: AUC, <0.1d (error < 0.1 x diameter), <2/5/10; median, mean, q1-q3: "
                 "matched errors")
    if adds.get("recall_0.1d") is not None:
        lines.append("ADD(-S): ADD for asymmetric objects, ADD-S for symmetric ones (LINEMOD)")
    lines += notes
    if "confidence_intervals" in scores:
        from u6d_bench.evaluation.compare import format_intervals

        lines += ["", format_intervals(scores["confidence_intervals"])]
    return "\n".join(lines)


from u6d_bench.evaluation.compare import format_comparison  # noqa: E402,F401 (re-export)


def write_comparison(evaluations: Mapping[str, Evaluation], out_dir, plots: bool = True,
                     paired: Mapping[str, dict] | None = None, removed: list | None = None,
                     *, figure_format: str = "png", dpi: int | None = None,
                     table: str | None = None):
    """comparison.json (label -> scores; with ``paired``, ``"paired_tests"`` too), overlaid
    curves (comparison_curves, comparison_recall, comparison_bop19 in ``figure_format``)
    and with ``table`` comparison_table.<ext>; outputs of an earlier run that this one
    does not write are deleted (and appended to ``removed``)."""
    from u6d_bench.evaluation.figures import DEFAULT_DPI, save_figure

    dpi = DEFAULT_DPI if dpi is None else int(dpi)
    ext = _figure_ext(figure_format)
    out = _out_dir(out_dir)
    paths = {"comparison": out / "comparison.json"}
    doc = {label: ev.scores for label, ev in evaluations.items()}
    if paired:
        doc["paired_tests"] = dict(paired)
    atomic_write(paths["comparison"], scores_json(doc).encode())
    scores = {label: ev.scores for label, ev in evaluations.items()}
    if table is not None:
        paths.update(write_tables(scores, out, table, per_object=False,
                                  stem="comparison_table"))
    title = ", ".join(evaluations)
    if plots and any(ev.aucs for ev in evaluations.values()):
        from u6d_bench.evaluation.figures import plot_recall

        paths["curves"] = save_figure(curves_figure(evaluations, title),
                                      out / f"comparison_curves.{ext}", dpi)
        paths["recall"] = plot_recall(evaluations, out / f"comparison_recall.{ext}", dpi,
                                      title=title)
    if plots and any((ev.scores.get("bop19") or {}).get("per_error")
                     for ev in evaluations.values()):
        paths["bop19_recalls"] = save_figure(bop19_figure(scores, title),
                                             out / f"comparison_bop19.{ext}", dpi)
    _remove_stale(out, _outputs(COMPARISON_FIGURES, COMPARISON_TABLES),
                  {p.name for p in paths.values()}, removed)
    return paths


def plot_bop19_recalls(all_scores: Mapping[str, dict], path, dpi: int | None = None,
                       title: str = "") -> Path:
    """:func:`bop19_figure` saved (format from the suffix)."""
    from u6d_bench.evaluation.figures import DEFAULT_DPI, save_figure

    return save_figure(bop19_figure(all_scores, title), path, dpi or DEFAULT_DPI)


def bop19_figure(all_scores: Mapping[str, dict], title: str = ""):
    """BOP19 recall against threshold for each error (VSD: the mean over the ten taus,
    with their range shaded); several score sets overlaid (label -> scores.json)."""
    from u6d_bench.evaluation.figures import (
        COINCIDE_DASH,
        VISUAL_ATOL,
        coincide_label,
        coinciding,
        figure_title,
        legend_outside,
        legend_width,
        panel_grid,
    )

    errors = [e for e in ("vsd", "mssd", "mspd")
              if any(e in ((sc.get("bop19") or {}).get("per_error") or {})
                     for sc in all_scores.values())]
    panels = []  # per error: [(name, thresholds, recalls per tau x threshold, label)]
    for e in errors:
        curves = []
        for label, sc in all_scores.items():
            per = ((sc.get("bop19") or {}).get("per_error") or {}).get(e)
            if not per:
                continue
            th = np.asarray(per["thresholds"], dtype=float)
            rec = 100.0 * np.asarray(per["recalls"], dtype=float).reshape(-1, len(th))
            name = f"{label}: " if label else ""
            curves.append((label or e.upper(), th, rec,
                           f"{name}AR {100 * per['average_recall']:.2f}"))
        same = coinciding([np.r_[th, rec.mean(axis=0)] for _, th, rec, _ in curves],
                          VISUAL_ATOL)
        labels = [coincide_label(t, curves[same[k][0]][0], same[k][1]) if k in same else t
                  for k, (_, _, _, t) in enumerate(curves)]
        panels.append((e, curves, labels, same))
    fig, axes = panel_grid(max(1, len(errors)),
                           legend_width([t for *_, labels, _ in panels for t in labels]))
    units = {"vsd": "VSD threshold θ (fraction of the diameter)",
             "mssd": "MSSD threshold (fraction of the diameter)",
             "mspd": "MSPD threshold (px × 640 / image width)"}
    for ax, (e, curves, labels, same) in zip(axes, panels):
        for k, (_, th, rec, _) in enumerate(curves):
            line = ax.plot(th, rec.mean(axis=0), marker="o", ms=3, label=labels[k],
                           linestyle=COINCIDE_DASH if k in same else "-",
                           zorder=2.1 if k in same else 2)[0]
            if len(rec) > 1:
                ax.fill_between(th, rec.min(axis=0), rec.max(axis=0), alpha=0.15,
                                color=line.get_color())
        ax.set_xlabel(units[e])
        ax.set_ylabel("recall (% of targets)")
        ax.set_ylim(0, 100)
        ax.set_title(f"BOP19 {e.upper()}" + (" (mean over the 10 τ)" if e == "vsd" else ""),
                     fontsize="medium")
        ax.grid(alpha=0.3)
        legend_outside(ax)
    figure_title(fig, title, _split_of(all_scores), "BOP19 recall vs threshold")
    return fig
