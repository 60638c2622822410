"""Error analysis of an evaluation: accuracy against visibility and distance, the
ADD-vs-IADD gap per object, and missing versus wrong (rotation / translation errors).

Computed from :class:`~u6d_bench.evaluation.evaluate.Evaluation`'s errors table, the
bundle and the result table; ``evaluate()`` stores it as ``scores["analysis"]`` and
``write_report`` draws ``accuracy_vs_visibility.png`` (:func:`plot_accuracy_vs_visibility`).
See ``docs/evaluation.md``, section 4.

* ADD(-S): ADD for objects without symmetry, ADD-S for the others (the YCB-Video
  papers' convention); a GT instance counts as recalled when its ADD(-S) is below 0.1 x
  the object's diameter. Missing instances (no estimate) are failures, as in the AUC.
* AUC per bin: the evaluation's own AUC (relative: per-object thresholds; absolute:
  VOCap), pooled over the bin's GT instances, for every metric in metres.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.datasets.visibility import VISIBILITY_BINS
from u6d_bench.symmetry.spec import SymmetryCase

#: Distance bins: this many equal-count bins of the GT's distances (edges rounded to cm),
#: so they depend on the split only and compare across result files.
DISTANCE_BINS = 5
#: Recall threshold: ADD(-S) below this fraction of the diameter.
RECALL_FRACTION = 0.1


def _bin_auc(kind: str, e, obj, thresholds, max_threshold_m) -> float | None:
    from u6d_bench.metrics.auc import absolute_auc, relative_auc

    if len(e) == 0:
        return None
    if kind == "relative":
        return relative_auc(e, obj, thresholds, curves=False).pooled
    return absolute_auc(e, obj, max_threshold_m, curves=False).pooled


def _add_or_adds(errors, bundle, results, matched) -> np.ndarray | None:
    """ADD for objects without symmetry, ADD-S for symmetric ones (metres, inf = missing)."""
    sym = _per_object(errors["obj_id"].to_numpy(), bundle,
                      lambda o: o.spec.case > SymmetryCase.NONE).astype(bool)
    cols = {}
    for key in ("add", "add_s"):
        if f"{key}_m" in errors:
            cols[key] = errors[f"{key}_m"].to_numpy(dtype=np.float64)
        else:  # not among the chosen metrics: compute it for the matched pairs
            cols[key] = _pair_metric(key, bundle, results, matched)
    return np.where(sym, cols["add_s"], cols["add"])


def _per_object(obj_ids: np.ndarray, bundle, value) -> np.ndarray:
    """``value(ObjectModel)`` for each GT row, evaluated once per object."""
    ids, inv = np.unique(np.asarray(obj_ids, dtype=np.int64), return_inverse=True)
    per = np.array([float(value(bundle.objects[int(i)])) for i in ids], dtype=np.float64)
    return per[inv] if len(ids) else np.zeros(0)


def _pair_metric(key, bundle, results, matched) -> np.ndarray:
    from u6d_bench.evaluation.pairs import pair_errors

    out = np.full(len(matched), np.inf)
    g = np.flatnonzero(matched >= 0)
    if len(g):
        e, _ = pair_errors([key], bundle, results, matched[g], g)
        out[g] = e[key]
    return out


def matched_estimates(errors, results) -> np.ndarray:
    """Row of the matched estimate per GT instance (-1 = missing), from ``*_line``.

    Uses the first metric's matching (the same for every metric unless several instances
    of one object share an image). Falls back to BOP's top-score rule when the result
    table has no unique line numbers (tables built in memory).
    """
    line_cols = [c for c in errors.columns if c.endswith("_line")]
    G = len(errors)
    lines = np.asarray(results.line)
    if line_cols and len(np.unique(lines)) == len(lines) and (lines > 0).all():
        li = errors[line_cols[0]].to_numpy()
        order = np.argsort(lines)
        pos = np.searchsorted(lines[order], li)
        pos = np.clip(pos, 0, max(len(lines) - 1, 0))
        out = np.full(G, -1, dtype=np.int64)
        ok = (li > 0) & (len(lines) > 0)
        if len(lines):
            out[ok] = order[pos[ok]]
        return out
    return _top_score_matches(errors, results)


def _top_score_matches(errors, results) -> np.ndarray:
    from u6d_bench.evaluation.match import assign
    from u6d_bench.evaluation.pairs import join

    gk = errors[["scene_id", "im_id", "obj_id"]].to_numpy(dtype=np.int64)
    cand = join(gk, results)
    return assign(cand, np.zeros(len(cand.pair_est)), len(gk))[1]


def _quartiles(a) -> list | None:
    a = np.asarray(a, dtype=np.float64)
    a = a[np.isfinite(a)]
    return None if len(a) == 0 else [float(v) for v in np.percentile(a, [25, 50, 75])]


def _binned(values, edges, errors, keys, kind, thresholds, max_thr, recalled, obj):
    rows = []
    for i in range(len(edges) - 1):
        lo, hi = edges[i], edges[i + 1]
        last = i == len(edges) - 2
        sel = (values >= lo) & ((values <= hi) if last else (values < hi))
        n = int(sel.sum())
        auc = {}
        for name, col in keys.items():
            e = errors[col].to_numpy(dtype=np.float64)[sel]
            use = ~np.isnan(e)
            auc[name] = _bin_auc(kind, e[use], obj[sel][use], thresholds, max_thr)
        rows.append({"range": [float(lo), float(hi)], "gt": n,
                     "recall_adds_0.1d": float(100.0 * recalled[sel].mean()) if n else None,
                     "auc": auc})
    return rows


def error_analysis(errors, bundle, results, scores: dict, *,
                   matched: np.ndarray | None = None) -> dict:
    """The ``analysis`` section of ``scores.json``.

    Parameters
    ----------
    errors : pandas.DataFrame
        :attr:`Evaluation.errors` (one row per GT instance, bundle order).
    bundle : Bundle
    results : ResultTable
        The estimates that were scored.
    scores : dict
        The rest of ``scores.json`` (options, per-object thresholds and AUCs).
    matched : (G,) int, optional
        The matched estimate's row per GT instance (-1: missing), as ``evaluate()``'s
        matching made it (its first metric's); without it, recovered from the errors
        table's ``*_line`` columns (:func:`matched_estimates`).

    Returns
    -------
    dict
        ``visibility`` and ``distance`` (bins: range, gt, recall_adds_0.1d in percent,
        auc per metric in percent), ``symmetry_gap`` (per object ADD and IADD AUC and the
        gap), ``missing_vs_wrong`` (counts, re in degrees and te in mm quartiles).
    """
    from u6d_bench.evaluation.pairs import _proper
    from u6d_bench.metrics.rotation_translation import re as rot_err
    from u6d_bench.metrics.rotation_translation import te as trans_err

    opts = scores["options"]
    kind = opts["auc"]
    per_obj = scores["per_object"]
    thresholds = {int(o): v.get("auc_threshold_m") for o, v in per_obj.items()}
    max_thr = opts.get("max_threshold_m") or 0.1
    keys = {name: f"{m['key']}_m" for name, m in scores["metrics"].items()
            if m["unit"] == "m" and f"{m['key']}_m" in errors}
    obj = errors["obj_id"].to_numpy(dtype=np.int64)
    G = len(errors)
    if matched is None:
        matched = matched_estimates(errors, results)
    adds = _add_or_adds(errors, bundle, results, matched)
    diam = _per_object(obj, bundle, lambda o: o.diameter_m)
    recalled = adds < RECALL_FRACTION * diam

    vis = errors["visib_fract"].to_numpy(dtype=np.float64)
    known = np.isfinite(vis)
    dist = np.linalg.norm(bundle.gt.t_m, axis=1) if G else np.zeros(0)
    if G:
        q = np.quantile(dist, np.linspace(0, 1, DISTANCE_BINS + 1))
        d_edges = np.unique(np.concatenate([[np.floor(q[0] * 100) / 100],
                                            np.round(q[1:-1], 2),
                                            [np.ceil(q[-1] * 100) / 100]]))
        if len(d_edges) < 2:
            d_edges = np.array([d_edges[0], d_edges[0] + 0.01])
    else:
        d_edges = np.array([0.0, 1.0])
    args = (errors, keys, kind, thresholds, max_thr, recalled, obj)
    vis_rows = _binned(np.where(known, vis, -1.0), VISIBILITY_BINS, *args)

    gap = {}
    m = scores["metrics"]
    if "ADD" in m and "IADD" in m:
        for o in sorted(per_obj, key=int):
            a, i = m["ADD"]["per_object"].get(o), m["IADD"]["per_object"].get(o)
            if a is None or i is None:
                continue
            gap[o] = {"name": per_obj[o]["name"], "symmetry": per_obj[o]["symmetry"],
                      "auc_add": a["auc"], "auc_iadd": i["auc"],
                      "gap": i["auc"] - a["auc"]}

    g = np.flatnonzero(matched >= 0)
    re_deg = np.full(G, np.nan)
    te_m = np.full(G, np.nan)
    for o in np.unique(obj[g]):
        sel = g[obj[g] == o]
        e = matched[sel]
        spec = bundle.objects[int(o)].spec
        Re, Rg = _proper(results.R[e]), _proper(bundle.gt.R[sel])
        re_deg[sel] = rot_err(Re, Rg, spec)
        te_m[sel] = trans_err(Re, results.t_m[e], Rg, bundle.gt.t_m[sel], spec)
    wrong = (matched >= 0) & ~recalled
    return {
        "recall": f"ADD(-S) < {RECALL_FRACTION:g} x diameter (ADD-S for symmetric objects)",
        "auc_metrics": list(keys),
        "visibility": {"bins": vis_rows, "unknown": int((~known).sum())},
        "distance": {"bins": _binned(dist, d_edges, *args),
                     "measure": "|t| of the GT pose (model origin to camera centre), metres"},
        "symmetry_gap": gap,
        "missing_vs_wrong": {
            "gt": G,
            "missing": int((matched < 0).sum()),
            "matched": int(len(g)),
            "wrong": int(wrong.sum()),
            "correct": int(recalled.sum()),
            "re_deg_quartiles": _quartiles(re_deg),
            "te_mm_quartiles": _quartiles(te_m * 1000.0),
            "wrong_re_deg_quartiles": _quartiles(re_deg[wrong]),
            "wrong_te_mm_quartiles": _quartiles(te_m[wrong] * 1000.0),
            "note": "re/te: BOP's rotation and translation errors, minimised over the "
                    "object's symmetries; quartiles 25/50/75 % of the matched instances",
        },
    }


def plot_accuracy_vs_visibility(scores: dict, path, dpi: int | None = None,
                                title: str = ""):
    """accuracy_vs_visibility.png (or .pdf, .svg): :func:`accuracy_vs_visibility_figure`."""
    from u6d_bench.evaluation.figures import DEFAULT_DPI, save_figure

    return save_figure(accuracy_vs_visibility_figure(scores, title), path, dpi or DEFAULT_DPI)


def accuracy_vs_visibility_figure(scores: dict, title: str = ""):
    """AUC and recall per visibility bin (left) and per distance bin (right), with the
    instance count per bin as grey bars; the legend right of the panels, coinciding
    curves marked, the method and split in the title."""
    from u6d_bench.evaluation.figures import figure_title, panel_grid

    an = scores["analysis"]
    fig, axes = panel_grid(2, 0.0, cols=2, panel_w=3.6, right_in=0.55)
    draw_accuracy_vs_visibility(fig, an, axes=axes, legend="outside")
    figure_title(fig, title, scores["bundle"]["split"], "accuracy vs visibility and distance")
    return fig


def draw_accuracy_vs_visibility(fig, an: dict, axes=None, legend: str = "inside") -> None:
    """Draw the two panels of an ``analysis`` dict onto a matplotlib Figure (``axes``: two
    given axes, else two subplots). ``legend="outside"``: one legend right of the second
    panel and its count axis (beyond the figure's edge: save with bbox_inches="tight", or
    draw on a constrained-layout figure, as the leaderboard's chart does), else inside
    the first panel."""
    from u6d_bench.evaluation.figures import (
        COINCIDE_DASH,
        LEGEND_PT,
        VISUAL_ATOL,
        coincide_label,
        coinciding,
    )

    panels = (("visibility", "visible fraction"), ("distance", "distance to camera (m)"))
    names = list(an["visibility"]["bins"][0]["auc"]) if an["visibility"]["bins"] else []

    def series(part):
        bins = an[part]["bins"]
        ys = [[np.nan if b["auc"][n] is None else b["auc"][n] for b in bins] for n in names]
        return ys + [[np.nan if b["recall_adds_0.1d"] is None else b["recall_adds_0.1d"]
                      for b in bins]]

    # curves that coincide in both panels (IADD = ADD without symmetric objects): dashed
    # on top, and said in the label
    both = [a + b for a, b in zip(series("visibility"), series("distance"))]
    same = coinciding(both, VISUAL_ATOL)
    short = [f"AUC {n}" for n in names] + ["recall ADD(-S)<0.1d"]
    labels = [coincide_label(t, short[same[j][0]], same[j][1]) if j in same else t
              for j, t in enumerate(short)]
    for k, (part, xlabel) in enumerate(panels):
        ax = fig.add_subplot(1, 2, k + 1) if axes is None else axes[k]
        bins = an[part]["bins"]
        x = np.arange(len(bins))
        counts = [b["gt"] for b in bins]
        ax2 = ax.twinx()
        ax2.bar(x, counts, color="0.85", width=0.7, zorder=0)
        ax2.set_ylim(0, max(1.0, 1.05 * max(counts, default=0)))
        if not any(counts):
            ax.text(0.5, 0.5, f"no {part} known", transform=ax.transAxes, ha="center",
                    va="center", color="0.4")
        ax2.set_ylabel("GT instances", color="0.45")
        ax.set_zorder(ax2.get_zorder() + 1)
        ax.patch.set_visible(False)
        for j, y in enumerate(series(part)):
            recall = j == len(names)
            ax.plot(x, y, marker="s" if recall else "o", label=labels[j],
                    color="k" if recall else None,
                    ls=COINCIDE_DASH if j in same else ("--" if recall else "-"),
                    zorder=2.1 if j in same else 2)
        # slanted: the distance bins' labels ("0.34-0.79") would run into each other
        ax.set_xticks(x, [f"{b['range'][0]:g}-{b['range'][1]:g}" for b in bins],
                      fontsize="small", rotation=25, ha="right", rotation_mode="anchor")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("accuracy (%)")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
        if part == "visibility" and an["visibility"]["unknown"]:
            ax.set_title(f"{an['visibility']['unknown']} instances without visibility",
                         fontsize="small")
        if k == 0 and legend != "outside":
            ax.legend(fontsize="x-small", loc="lower right")
        elif k == 1 and legend == "outside":
            # right of the panel and of its count axis' ticks and label (0.65 in)
            width_in = ax.get_position().width * fig.get_figwidth()
            ax.legend(*axes[0].get_legend_handles_labels(), loc="upper left",
                      bbox_to_anchor=(1.0 + 0.65 / width_in, 1.0), borderaxespad=0.0,
                      fontsize=LEGEND_PT)
