"""Reports of an evaluation: scores.json, errors.csv, curves.png, per_object.png, tables.

Several result files side by side (:func:`write_comparison`): one table, overlaid curves,
and every file's scores in comparison.json.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o):
    """inf/NaN -> None (strict JSON), recursively."""
    if isinstance(o, float) or isinstance(o, np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def scores_json(scores: dict) -> str:
    """``scores`` as strict, stable JSON text (keys in insertion order)."""
    return json.dumps(_clean(scores), indent=1, default=_json_default, allow_nan=False) + "\n"


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _out_dir(out_dir) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise U6DError(f"cannot create the output folder ({e.strerror})", path=out,
                       hint="choose another --out.") from None
    return out


def errors_csv(evaluation) -> str:
    """The errors table as CSV: ids, name, each metric in mm (px, deg), matched lines."""
    df = evaluation.errors
    cols = [c for c in df.columns if not c.endswith("_m")]
    return df[cols].to_csv(index=False, float_format="%.6g", na_rep="nan")


def write_report(evaluation, out_dir, plots: bool = True) -> dict[str, Path]:
    """Write scores.json, errors.csv and (``plots``) curves.png, per_object.png.

    Returns
    -------
    dict name -> Path
    """
    out = _out_dir(out_dir)
    paths = {"scores": out / "scores.json", "errors": out / "errors.csv"}
    _atomic_write(paths["scores"], scores_json(evaluation.scores).encode())
    _atomic_write(paths["errors"], errors_csv(evaluation).encode())
    if plots and evaluation.aucs:
        paths["curves"] = plot_curves({"": evaluation}, out / "curves.png")
        paths["per_object"] = plot_per_object(evaluation, out / "per_object.png")
    if plots and (evaluation.scores.get("bop19") or {}).get("per_error"):
        paths["bop19_recalls"] = plot_bop19_recalls({"": evaluation.scores}, out / "bop19.png")
    return paths


def _figure(n_panels: int, width: float = 4.2, height: float = 3.6):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = 2 if n_panels == 4 else min(n_panels, 3)
    rows = max(1, math.ceil(n_panels / cols))
    fig = Figure(figsize=(width * cols, height * rows))
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n_panels)]
    return fig, axes


def plot_curves(evaluations: Mapping[str, object], path) -> Path:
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
        ax.legend(loc="lower right", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return Path(path)


def plot_per_object(evaluation, path) -> Path:
    """AUC per object (bars grouped by object, one colour per metric)."""
    metrics = list(evaluation.aucs)
    objs = sorted({o for r in evaluation.aucs.values() for o in r.per_object})
    names = {int(k): v.get("name", "") for k, v in evaluation.scores["per_object"].items()}
    fig, (ax,) = _figure(1, width=max(6.0, 0.6 * len(objs) * max(1, len(metrics)) + 2), height=4)
    w = 0.8 / max(1, len(metrics))
    x = np.arange(len(objs))
    for i, m in enumerate(metrics):
        vals = [evaluation.aucs[m].per_object.get(o, np.nan) for o in objs]
        ax.bar(x + i * w - 0.4 + w / 2, vals, width=w, label=m)
    ax.set_xticks(x, [f"{o} {names.get(o, '')}".strip() for o in objs], rotation=45,
                  ha="right", fontsize="small")
    ax.set_ylabel("AUC (%)")
    ax.set_ylim(0, 112)  # room for the legend above the bars
    ax.set_yticks(range(0, 101, 20))
    ax.legend(fontsize="small", ncol=max(1, len(metrics)), loc="upper center")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return Path(path)


def _fmt(v, nd=2) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def _median(entry: dict) -> str:
    v = entry.get("median_error")
    if v is None:
        return "-"
    unit = entry["unit"]
    return f"{v * 1000:.1f} mm" if unit == "m" else f"{v:.2f} {unit}"


#: The BOP figures shown (scores.json entry, key, label); values are fractions, as the toolkit's.
BOP_ROWS = (
    ("bop19", "bop19_average_recall_vsd", "AR_VSD (BOP19)"),
    ("bop19", "bop19_average_recall_mssd", "AR_MSSD (BOP19)"),
    ("bop19", "bop19_average_recall_mspd", "AR_MSPD (BOP19)"),
    ("bop19", "bop19_average_recall", "AR (BOP19)"),
    ("bop24", "bop24_mAP_mssd", "mAP_MSSD (BOP24)"),
    ("bop24", "bop24_mAP_mssd_mm", "mAP_MSSD_mm (BOP24)"),
    ("bop24", "bop24_mAP_mspd", "mAP_MSPD (BOP24)"),
    ("bop24", "bop24_mAP", "mAP (BOP24)"),
    ("bop24", "bop25_mAP", "mAP (BOP25)"),
    ("bop24", "bop25_mAP_mm", "mAP_mm (BOP25)"),
)


def _bop_rows(all_scores: Mapping[str, dict]) -> list[list[str]]:
    rows = []
    for entry, key, label in BOP_ROWS:
        vals = [s.get(entry, {}).get(key) for s in all_scores.values()]
        if any(v is not None for v in vals):
            rows.append([label] + [_fmt(v, 4) for v in vals])
    return rows


def format_table(scores: dict) -> str:
    """A compact terminal table of one scores dict."""
    rows = [("metric", "AUC pooled", "AUC mean/obj", "median (matched)")]
    for name, e in scores["metrics"].items():
        rows.append((name, _fmt(e.get("auc_pooled")), _fmt(e.get("auc_mean_per_object")),
                     _median(e)))
    for label, value in _bop_rows({"": scores}):
        rows.append((label, value, "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                       enumerate(zip(r, widths))) for r in rows]
    c = scores["counts"]
    o = scores["options"]
    thr = (f"relative ({o['auc_factor']:g} x {o['auc_threshold']})" if o["auc"] == "relative"
           else f"absolute (VOCap, max {o['max_threshold_m']:g} m)")
    lines.insert(1, "-" * len(lines[0]))
    lines.append(f"GT {c['gt']} | matched {c['matched']} | missing {c['missing']} | "
                 f"extra {c['extra']} | AUC {thr} | split {scores['bundle']['split']}")
    excl = {n: e["objects_excluded"] for n, e in scores["metrics"].items()
            if e["objects_excluded"]}
    for n, ex in excl.items():
        lines.append(f"{n}: objects {', '.join(ex)} excluded (no finite symmetry group)")
    return "\n".join(lines)


def format_comparison(all_scores: Mapping[str, dict]) -> str:
    """Several result files side by side: pooled AUC (mean per object) per metric."""
    labels = list(all_scores)
    metrics = list(dict.fromkeys(m for s in all_scores.values() for m in s["metrics"]))
    rows = [["metric"] + labels]
    for m in metrics:
        row = [m]
        for lab in labels:
            e = all_scores[lab]["metrics"].get(m)
            row.append("-" if e is None or e.get("auc_pooled") is None else
                       f"{e['auc_pooled']:.2f} ({e['auc_mean_per_object']:.2f})")
        rows.append(row)
    rows.extend(_bop_rows(all_scores))
    for k in ("matched", "missing", "extra"):
        rows.append([k] + [str(all_scores[lab]["counts"][k]) for lab in labels])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                       enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    lines.append("AUC: pooled (mean of per-object AUCs)")
    return "\n".join(lines)


def write_comparison(evaluations: Mapping[str, object], out_dir, plots: bool = True):
    """comparison.json (label -> scores) and overlaid curves for several evaluations."""
    out = _out_dir(out_dir)
    paths = {"comparison": out / "comparison.json"}
    doc = {label: ev.scores for label, ev in evaluations.items()}
    _atomic_write(paths["comparison"], scores_json(doc).encode())
    if plots and any(ev.aucs for ev in evaluations.values()):
        paths["curves"] = plot_curves(evaluations, out / "comparison_curves.png")
    if plots and any((ev.scores.get("bop19") or {}).get("per_error")
                     for ev in evaluations.values()):
        paths["bop19_recalls"] = plot_bop19_recalls(doc, out / "comparison_bop19.png")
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
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return Path(path)
