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


#: Every file write_report may write: a rerun removes those it does not write this time.
REPORT_FILES = ("scores.json", "errors.csv", "curves.png", "per_object.png", "recall.png",
                "accuracy_vs_visibility.png", "bop19.png")


def write_report(evaluation: Evaluation, out_dir, plots: bool = True,
                 removed: list | None = None) -> dict[str, Path]:
    """Write scores.json, errors.csv and (``plots``) curves.png, per_object.png, recall.png and
    accuracy_vs_visibility.png.

    Report files of an earlier run that this run does not write (plots after
    ``plots=False``) are deleted, so a folder never mixes two runs; their paths are
    appended to ``removed`` when given.

    Returns
    -------
    dict name -> Path
    """
    out = _out_dir(out_dir)
    paths = {"scores": out / "scores.json", "errors": out / "errors.csv"}
    atomic_write(paths["scores"], scores_json(evaluation.scores).encode())
    atomic_write(paths["errors"], errors_csv(evaluation).encode())
    if plots and evaluation.aucs:
        from u6d_bench.evaluation.figures import plot_recall

        paths["curves"] = plot_curves({"": evaluation}, out / "curves.png")
        paths["per_object"] = plot_per_object(evaluation, out / "per_object.png")
        if any(e["unit"] == "m" for e in evaluation.scores["metrics"].values()):
            paths["recall"] = plot_recall({"": evaluation}, out / "recall.png")
    if plots and "analysis" in evaluation.scores:
        from u6d_bench.evaluation.analysis import plot_accuracy_vs_visibility

        paths["accuracy_vs_visibility"] = plot_accuracy_vs_visibility(
            evaluation.scores, out / "accuracy_vs_visibility.png")
    if plots and (evaluation.scores.get("bop19") or {}).get("per_error"):
        paths["bop19_recalls"] = plot_bop19_recalls({"": evaluation.scores}, out / "bop19.png")
    written = {p.name for p in paths.values()}
    for name in REPORT_FILES:
        stale = out / name
        if name not in written and stale.is_file():
            stale.unlink()
            if removed is not None:
                removed.append(stale)
    return paths


def _figure(n_panels: int, width: float = 4.2, height: float = 3.6):
    from u6d_bench.evaluation.figures import new_figure

    cols = 2 if n_panels == 4 else min(n_panels, 3)
    rows = max(1, math.ceil(n_panels / cols))
    fig = new_figure(width * cols, height * rows)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n_panels)]
    return fig, axes


def plot_curves(evaluations: Mapping[str, Evaluation], path) -> Path:
    """Accuracy vs threshold per metric; several evaluations overlaid (label -> Evaluation)."""
    metrics = list(dict.fromkeys(m for ev in evaluations.values() for m in ev.aucs))
    fig, axes = _figure(max(1, len(metrics)))
    for ax, m in zip(axes, metrics):
        for label, ev in evaluations.items():
            res = ev.aucs.get(m)
            if res is None:
                continue
            name = f"{label}: " if label else ""
            ax.step(res.curve_x, res.curve_y, where="post",
                    label=f"{name}AUC {res.pooled:.2f}")
        kind = next(iter(evaluations.values())).aucs[m].kind if metrics else "relative"
        ax.set_xlabel("error / threshold" if kind == "relative" else "threshold (m)")
        ax.set_ylabel("accuracy (%)")
        ax.set_ylim(0, 100)
        ax.set_xlim(0, next(iter(evaluations.values())).aucs[m].max_threshold)
        ax.set_title(m)
        ax.grid(alpha=0.3)
        from u6d_bench.evaluation.figures import legend_outside

        legend_outside(ax)
    fig.savefig(path, dpi=90)
    return Path(path)


def plot_per_object(evaluation: Evaluation, path) -> Path:
    """AUC per object (bars grouped by object, one colour per metric), sized for the number
    of objects (several rows of panels for many); an object excluded from a metric is a
    hatched grey "n/a" bar, unlike a zero AUC."""
    from u6d_bench.evaluation.figures import (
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
    per_row = max(1, math.ceil(len(objs) / n_rows))
    w = 0.8 / max(1, len(metrics))
    colours = [f"C{i}" for i in range(len(metrics))]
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
                ax.bar(pos[na], 100, width=w, color="none", edgecolor="0.6", hatch="//",
                       label="n/a (excluded)" if r == 0 and i == min(
                           j for j, mm in enumerate(metrics) if np.isnan(vals[mm]).any())
                       else None)
                for p in pos[na]:
                    ax.text(p, 50, "n/a", rotation=90, ha="center", va="center",
                            fontsize="small", color="0.4")
        ax.set_xticks(x, [f"{objs[i]} {names.get(objs[i], '')}".strip() for i in idx],
                      rotation=45, ha="right")
        ax.set_xlim(-0.6, max(per_row, 1) - 0.4)
        ax.set_ylabel("AUC (%)")
        ax.set_ylim(0, 100)
        ax.grid(axis="y", alpha=0.3)
        if r == 0:
            legend_outside(ax)
    fig.savefig(path, dpi=90)
    return Path(path)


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
                     paired: Mapping[str, dict] | None = None, removed: list | None = None):
    """comparison.json (label -> scores; with ``paired``, ``"paired_tests"`` too) and
    overlaid curves (comparison_curves.png, comparison_recall.png); plots of an earlier
    run that this one does not write are deleted (and appended to ``removed``)."""
    out = _out_dir(out_dir)
    paths = {"comparison": out / "comparison.json"}
    doc = {label: ev.scores for label, ev in evaluations.items()}
    if paired:
        doc["paired_tests"] = dict(paired)
    atomic_write(paths["comparison"], scores_json(doc).encode())
    if plots and any(ev.aucs for ev in evaluations.values()):
        from u6d_bench.evaluation.figures import plot_recall

        paths["curves"] = plot_curves(evaluations, out / "comparison_curves.png")
        paths["recall"] = plot_recall(evaluations, out / "comparison_recall.png")
    if plots and any((ev.scores.get("bop19") or {}).get("per_error")
                     for ev in evaluations.values()):
        paths["bop19_recalls"] = plot_bop19_recalls(doc, out / "comparison_bop19.png")
    written = {p.name for p in paths.values()}
    for name in ("comparison_curves.png", "comparison_recall.png", "comparison_bop19.png"):
        if name not in written and (out / name).is_file():
            (out / name).unlink()
            if removed is not None:
                removed.append(out / name)
    return paths


def plot_bop19_recalls(all_scores: Mapping[str, dict], path) -> Path:
    """BOP19 recall against threshold for each error (VSD: the mean over the ten taus,
    with their range shaded); several score sets overlaid (label -> scores.json)."""
    errors = [e for e in ("vsd", "mssd", "mspd")
              if any(e in ((sc.get("bop19") or {}).get("per_error") or {})
                     for sc in all_scores.values())]
    fig, axes = _figure(max(1, len(errors)))
    units = {"vsd": "theta (VSD error)", "mssd": "threshold (x diameter)",
             "mspd": "threshold (px x 640 / width)"}
    for ax, e in zip(axes, errors):
        for label, sc in all_scores.items():
            per = ((sc.get("bop19") or {}).get("per_error") or {}).get(e)
            if not per:
                continue
            th = np.asarray(per["thresholds"], dtype=float)
            rec = 100.0 * np.asarray(per["recalls"], dtype=float).reshape(-1, len(th))
            name = f"{label}: " if label else ""
            line = ax.plot(th, rec.mean(axis=0), marker="o", ms=3,
                           label=f"{name}AR {100 * per['average_recall']:.1f}")[0]
            if len(rec) > 1:
                ax.fill_between(th, rec.min(axis=0), rec.max(axis=0), alpha=0.15,
                                color=line.get_color())
        ax.set_xlabel(units[e])
        ax.set_ylabel("recall (%)")
        ax.set_ylim(0, 100)
        ax.set_title(f"BOP19 {e.upper()}")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize="small")
    fig.savefig(path, dpi=90)
    return Path(path)
