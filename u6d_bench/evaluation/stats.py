"""What papers quote besides the AUC: recall at 0.1 x diameter, ADD(-S), error statistics.

* **Recall at 0.1 d** per metric in metres: the share (percent) of GT instances whose
  matched error is below 0.1 x the object's diameter (missing estimates fail; the strict
  ``<`` of LINEMOD and BOP).
* **ADD(-S)**: the LINEMOD convention, ADD for asymmetric objects and ADD-S for the
  symmetric ones (any symmetry group but C1 in the bundle's spec), at 0.1 d: the most
  quoted LINEMOD / YCB-V number. Needs the ADD column for the asymmetric objects and the
  ADD-S column for the symmetric ones.
* **Error statistics** of the matched instances (mean, quartiles) and the share of all
  evaluated instances under 2, 5 and 10 mm (px, deg for metrics in those units).
* **Per-object AR** (BOP19 modes): from each GT instance's fraction of thresholds at
  which it is correctly matched.

Everything works on per-GT arrays (the evaluation's errors table), so the bootstrap
(:mod:`u6d_bench.evaluation.bootstrap`) resamples the same quantities.
"""

from __future__ import annotations

import numpy as np

#: Recall threshold as a fraction of the object diameter (LINEMOD's 10 %).
DIAMETER_FRACTION = 0.1
#: Shares of instances under these errors (mm for metric errors in metres, else the unit).
SHARE_UNDER = (2, 5, 10)
#: The name of the combined ADD / ADD-S entry in scores.json.
ADD_OR_ADD_S = "ADD(-S)"


def error_statistics(errors: np.ndarray, unit: str) -> dict:
    """Mean, quartiles and shares under 2/5/10 mm (px, deg) of one metric's per-GT errors.

    Parameters
    ----------
    errors : (G,) float
        Matched error per GT instance in the metric's unit (m, px, deg); ``inf`` missing,
        NaN where the metric does not apply (left out of everything).
    unit : str
        The metric's unit; errors in metres are reported in millimetres.

    Returns
    -------
    dict
        ``unit`` (mm, px or deg), ``mean``, ``q1``, ``median``, ``q3`` (matched instances
        only; None if none), ``share_under`` {"2": %, "5": %, "10": %} over every evaluated
        instance (missing = not under), ``matched``, ``evaluated``.
    """
    e = np.asarray(errors, dtype=np.float64)
    e = e[~np.isnan(e)]
    scale, shown = (1000.0, "mm") if unit == "m" else (1.0, unit)
    fin = e[np.isfinite(e)] * scale
    q = np.percentile(fin, [25, 50, 75]) if len(fin) else [None] * 3
    return {
        "unit": shown,
        "mean": float(fin.mean()) if len(fin) else None,
        "q1": None if q[0] is None else float(q[0]),
        "median": None if q[1] is None else float(q[1]),
        "q3": None if q[2] is None else float(q[2]),
        "share_under": {str(s): (100.0 * float(np.mean(e * scale < s)) if len(e) else None)
                        for s in SHARE_UNDER},
        "matched": int(len(fin)),
        "evaluated": int(len(e)),
    }


def gt_diameters(scores: dict, obj_id: np.ndarray) -> np.ndarray:
    """Each GT instance's object diameter (m) from ``scores["per_object"]``."""
    return per_gt_value(scores, obj_id, "diameter_m")


def per_gt_value(scores: dict, obj_id: np.ndarray, field: str) -> np.ndarray:
    """``scores["per_object"][obj][field]`` for each GT instance's object (vectorised)."""
    ids, inv = np.unique(np.asarray(obj_id, dtype=np.int64), return_inverse=True)
    vals = np.array([float(scores["per_object"][str(int(o))][field]) for o in ids])
    return vals[inv.reshape(-1)] if len(ids) else np.zeros(0)


def symmetric_objects(scores: dict) -> list[int]:
    """Objects with any symmetry (group other than C1) in the bundle's spec."""
    return sorted(int(k) for k, v in scores["per_object"].items() if v["symmetry"] != "C1")


def add_or_add_s_errors(scores: dict, errors) -> np.ndarray | None:
    """Per-GT ADD error for asymmetric objects, ADD-S for symmetric ones (m), or None when a
    needed column was not computed."""
    obj = errors["obj_id"].to_numpy()
    sym = np.isin(obj, symmetric_objects(scores))
    cols = set(errors.columns)
    if (~sym).any() and "add_m" not in cols or sym.any() and "add_s_m" not in cols:
        return None
    out = np.full(len(obj), np.nan)
    if (~sym).any():
        out[~sym] = errors["add_m"].to_numpy()[~sym]
    if sym.any():
        out[sym] = errors["add_s_m"].to_numpy()[sym]
    return out


def recall_hits(scores: dict, errors, fraction: float = DIAMETER_FRACTION) -> dict:
    """Per-GT hits at ``fraction`` x diameter: name -> (hit (G,) float, counted (G,) bool).

    One entry per metric in metres (its display name) and :data:`ADD_OR_ADD_S` when it can
    be formed. ``counted`` is False where the metric does not apply (NaN error).
    """
    obj = errors["obj_id"].to_numpy()
    thr = fraction * gt_diameters(scores, obj)
    out = {}
    cols = {name: e["key"] for name, e in scores["metrics"].items() if e["unit"] == "m"}
    series = {name: errors[f"{key}_m"].to_numpy() for name, key in cols.items()}
    combined = add_or_add_s_errors(scores, errors)
    if combined is not None:
        series[ADD_OR_ADD_S] = combined
    for name, e in series.items():
        counted = ~np.isnan(e)
        with np.errstate(invalid="ignore"):
            out[name] = ((e < thr) & counted).astype(np.float64), counted
    return out


def _ratio(hit, counted, obj=None) -> tuple[float | None, dict]:
    n = counted.sum()
    pooled = 100.0 * float(hit[counted].sum() / n) if n else None
    per = {}
    if obj is not None:
        for o in np.unique(obj[counted]):
            sel = counted & (obj == o)
            per[str(int(o))] = 100.0 * float(hit[sel].mean())
    return pooled, per


def add_statistics(scores: dict, errors, fraction: float = DIAMETER_FRACTION) -> None:
    """Add error statistics and recalls at ``fraction`` x diameter to ``scores`` in place.

    Per metric: ``error_stats`` (:func:`error_statistics`); for metrics in metres also
    ``recall_0.1d`` (percent) and, per object, ``recall_0.1d``. At the top level
    ``add_or_add_s`` (recall, per object, the symmetric objects and the rule), or a note
    saying which column is missing.
    """
    key = f"recall_{fraction:g}d"
    obj = errors["obj_id"].to_numpy()
    for entry in scores["metrics"].values():
        unit = entry["unit"]
        col = f"{entry['key']}_m" if unit == "m" else f"{entry['key']}_{unit}"
        entry["error_stats"] = error_statistics(errors[col].to_numpy(), unit)
    hits = recall_hits(scores, errors, fraction)
    for name, (hit, counted) in hits.items():
        pooled, per = _ratio(hit, counted, obj)
        if name == ADD_OR_ADD_S:
            scores["add_or_add_s"] = {
                key: pooled, "per_object": per, "symmetric_objects": symmetric_objects(scores),
                "rule": f"error < {fraction:g} x diameter; ADD for asymmetric objects, ADD-S "
                        "for symmetric ones (LINEMOD convention; symmetric = any group "
                        "but C1 in the bundle's spec)"}
            continue
        entry = scores["metrics"][name]
        entry[key] = pooled
        for o, v in per.items():
            if o in entry["per_object"]:
                entry["per_object"][o][key] = v
    if ADD_OR_ADD_S not in hits:
        scores["add_or_add_s"] = {key: None, "note": "needs ADD (asymmetric objects) and "
                                  "ADD-S (symmetric objects) in --metrics"}


def per_object_ar(hits: np.ndarray, valid: np.ndarray, obj_id: np.ndarray) -> dict:
    """Per-object average recall (percent) of a BOP mode.

    Parameters
    ----------
    hits : (G,) float
        Per GT instance the fraction of the mode's thresholds at which it is correctly
        matched (the mean over thresholds of BOP's per-threshold match).
    valid : (G,) bool
        Targets (BOP's visibility filter); the others are left out.
    obj_id : (G,) int

    Returns
    -------
    dict str(obj_id) -> AR in percent (objects without a target are left out)
    """
    _, per = _ratio(np.asarray(hits, np.float64), np.asarray(valid, bool), np.asarray(obj_id))
    return per


def recall_curve(errors_m: np.ndarray, diameters_m: np.ndarray,
                 fractions: np.ndarray) -> np.ndarray:
    """Recall (percent) at each threshold ``fraction x diameter`` (NaN errors left out)."""
    e = np.asarray(errors_m, dtype=np.float64)
    use = ~np.isnan(e)
    if not use.any():
        return np.zeros(len(fractions))
    r = np.sort(e[use] / np.asarray(diameters_m, dtype=np.float64)[use])
    return np.searchsorted(r, np.asarray(fractions), side="left") * 100.0 / len(r)
