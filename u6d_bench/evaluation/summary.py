"""Per-GT errors -> the summaries in ``scores.json``: per object and per metric.

:func:`u6d_bench.evaluation.evaluate` matches estimates to GT instances and hands this
module one error per GT instance and metric; from them it builds

* ``scores["per_object"]`` (:func:`object_summaries`, typed as
  :class:`~u6d_bench.evaluation.scores.ObjectSummary`): GT, matched, missing and extra
  counts, symmetry group, sizes in metres and the relative-AUC threshold;
* ``scores["metrics"]`` (:func:`metric_summaries`, typed as
  :class:`~u6d_bench.evaluation.scores.MetricScore`): instances evaluated, median and
  mean matched error and the AUC (relative or absolute, pooled and per object).

Recall at 0.1 d, ADD(-S) and the error statistics are added afterwards from the errors
table (:mod:`u6d_bench.evaluation.stats`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from u6d_bench.evaluation.match import Candidates, assign
from u6d_bench.metrics.registry import METRICS, display_name

if TYPE_CHECKING:
    from u6d_bench.metrics.auc import AUCResult


@dataclass(frozen=True)
class AUCOptions:
    """How the AUCs are computed (``evaluate``'s AUC options).

    Attributes
    ----------
    kind : str
        "relative" (errors normalised by a per-object threshold, pooled) or "absolute"
        (the YCB-V toolbox's VOCap with ``max_threshold_m``).
    max_threshold_m : float
        Upper end of the absolute AUC, metres (unused for relative AUCs).
    threshold : str
        "box_diagonal" or "diameter": the object size behind the relative threshold.
    factor : float
        Relative threshold = ``factor`` x that size (the paper: 0.5).
    """

    kind: str = "relative"
    max_threshold_m: float = 0.1
    threshold: str = "box_diagonal"
    factor: float = 0.5


def matched_gt(cand: Candidates, per_gt: Mapping[str, np.ndarray], keys: Sequence[str],
               n_gt: int) -> np.ndarray:
    """Which GT instances got an estimate.

    The same set for every metric's matching unless several instances share a group;
    then the first metric's choice counts. Where that metric does not apply (NaN) the
    score-order matching with zero errors decides.

    Parameters
    ----------
    cand : Candidates
        The kept estimates and their (estimate, GT) pairs.
    per_gt : mapping key -> (G,) float
        Matched error per GT instance and metric, in the metric's unit (``inf`` missing,
        NaN where the metric does not apply).
    keys : sequence of str
        The metrics' registry keys, in the evaluation's order.
    n_gt : int
        Number of GT instances G.

    Returns
    -------
    (G,) bool
    """
    P = len(cand.pair_est)
    if keys:
        matched = np.isfinite(per_gt[keys[0]])
        nan_rows = np.isnan(per_gt[keys[0]])
        if nan_rows.any():
            matched[nan_rows] = assign(cand, np.zeros(P), n_gt)[1][nan_rows] >= 0
        return matched
    return assign(cand, np.zeros(P), n_gt)[1] >= 0


def relative_thresholds(bundle, obj_ids: Sequence[int],
                        options: AUCOptions) -> dict[int, float] | None:
    """Per-object relative-AUC thresholds in metres, or None for absolute AUCs.

    Parameters
    ----------
    bundle : Bundle
        Its ``objects`` give each object's box diagonal and diameter (m).
    obj_ids : sequence of int
        The objects with GT instances.
    options : AUCOptions

    Returns
    -------
    dict obj_id -> float or None
        ``options.factor`` x the object's ``options.threshold`` size, metres.
    """
    if options.kind != "relative":
        return None
    from u6d_bench.metrics.auc import auc_thresholds

    return auc_thresholds({o: bundle.objects[o] for o in obj_ids}, options.threshold,
                          options.factor)


def object_summaries(
    bundle,
    obj_ids: Sequence[int],
    gt_obj_id: np.ndarray,
    matched: np.ndarray,
    extra_obj_id: np.ndarray,
    names: Mapping[int, str],
    thresholds: Mapping[int, float] | None = None,
) -> dict[str, dict]:
    """``scores["per_object"]``: counts and sizes per object.

    Parameters
    ----------
    bundle : Bundle
        Its ``objects`` give the symmetry group and the sizes (m).
    obj_ids : sequence of int
        The objects with GT instances, ascending.
    gt_obj_id : (G,) int
        Object id of each GT instance.
    matched : (G,) bool
        GT instances that got an estimate (:func:`matched_gt`).
    extra_obj_id : (X,) int
        Object id of each extra (unmatched) estimate.
    names : mapping obj_id -> str
        Object names ("" where unknown).
    thresholds : mapping obj_id -> float, optional
        Relative-AUC thresholds in metres (``auc_threshold_m``; left out when None).

    Returns
    -------
    dict str(obj_id) -> dict
        ``name``, ``gt``, ``matched``, ``missing``, ``extra``, ``symmetry``,
        ``diameter_m``, ``box_diagonal_m`` (and ``auc_threshold_m``), in that order.
    """
    out: dict[str, dict] = {}
    for oid in obj_ids:
        sel = gt_obj_id == oid
        obj = bundle.objects[oid]
        out[str(oid)] = {
            "name": names.get(oid, ""),
            "gt": int(sel.sum()),
            "matched": int(matched[sel].sum()),
            "missing": int((~matched[sel]).sum()),
            "extra": int((extra_obj_id == oid).sum()),
            "symmetry": obj.spec.group_name,
            "diameter_m": float(obj.diameter_m),
            "box_diagonal_m": float(obj.box_diagonal_m),
        }
    if thresholds is not None:
        for oid in obj_ids:
            out[str(oid)]["auc_threshold_m"] = thresholds[oid]
    return out


def metric_summary(
    key: str,
    errors: np.ndarray,
    gt_obj_id: np.ndarray,
    excluded: Mapping[int, str],
    names: Mapping[int, str],
    options: AUCOptions,
    thresholds: Mapping[int, float] | None = None,
) -> tuple[dict, AUCResult | None]:
    """One metric's entry of ``scores["metrics"]`` and its AUC.

    Parameters
    ----------
    key : str
        The metric's registry key.
    errors : (G,) float
        Matched error per GT instance in the metric's unit (m, px or deg); ``inf``
        missing, NaN where the metric does not apply (left out of everything).
    gt_obj_id : (G,) int
        Object id of each GT instance.
    excluded : mapping obj_id -> str
        Objects the metric skipped, with the reason.
    names : mapping obj_id -> str
        Object names ("" where unknown).
    options : AUCOptions
    thresholds : mapping obj_id -> float, optional
        Relative-AUC thresholds in metres (required when ``options.kind`` is relative).

    Returns
    -------
    entry : dict
        ``key``, ``unit``, ``objects_excluded``, ``gt_evaluated``, ``median_error`` and
        ``mean_error_matched`` (matched instances, the metric's unit; None if none),
        ``auc_kind``, ``auc_pooled``, ``auc_mean_per_object`` (percent) and
        ``per_object``; a metric without an AUC (px, deg) has None there and a ``note``.
    auc : AUCResult or None
        The AUC with its curves (None for a metric without an AUC).

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.evaluation.summary import AUCOptions, metric_summary
    >>> errors = np.array([0.0, 0.025, np.inf])  # metres; inf = no estimate
    >>> entry, res = metric_summary("add", errors, np.array([1, 1, 1]), {}, {1: "cube"},
    ...                             AUCOptions(), thresholds={1: 0.05})
    >>> entry["gt_evaluated"], entry["median_error"], float(entry["auc_pooled"])
    (3, 0.0125, 50.0)
    >>> entry, res = metric_summary("re", np.array([1.5, np.inf]), np.array([1, 1]), {}, {},
    ...                             AUCOptions())  # degrees: no AUC
    >>> entry["note"], res
    ('no AUC for a metric in deg; see median_error', None)
    """
    from u6d_bench.metrics.auc import absolute_auc, relative_auc

    unit = METRICS[key].unit
    use = ~np.isnan(errors)
    fin = errors[use & np.isfinite(errors)]
    entry = {
        "key": key,
        "unit": unit,
        "objects_excluded": {str(o): r for o, r in excluded.items()},
        "gt_evaluated": int(use.sum()),
        "median_error": float(np.median(fin)) if len(fin) else None,
        "mean_error_matched": float(np.mean(fin)) if len(fin) else None,
    }
    if METRICS[key].auc is None:
        entry.update({"auc_kind": None, "auc_pooled": None, "auc_mean_per_object": None,
                      "per_object": {},
                      "note": f"no AUC for a metric in {unit}; see median_error"})
        return entry, None
    if options.kind == "relative":
        assert thresholds is not None  # relative_thresholds gives them for relative AUCs
        res = relative_auc(errors[use], gt_obj_id[use], thresholds)
    else:
        res = absolute_auc(errors[use], gt_obj_id[use], options.max_threshold_m)
    entry.update({
        "auc_kind": res.kind,
        "auc_pooled": res.pooled,
        "auc_mean_per_object": res.mean_per_object,
        "per_object": {str(o): {"name": names.get(o, ""), "auc": v, "gt": int(res.counts[o])}
                       for o, v in res.per_object.items()},
    })
    return entry, res


def metric_summaries(
    keys: Sequence[str],
    per_gt: Mapping[str, np.ndarray],
    gt_obj_id: np.ndarray,
    excluded: Mapping[str, Mapping[int, str]],
    names: Mapping[int, str],
    options: AUCOptions,
    thresholds: Mapping[int, float] | None = None,
) -> tuple[dict[str, dict], dict[str, AUCResult]]:
    """:func:`metric_summary` for every metric, keyed by display name.

    Parameters
    ----------
    keys : sequence of str
        The metrics' registry keys, in the evaluation's order.
    per_gt : mapping key -> (G,) float
        Matched error per GT instance and metric (see :func:`metric_summary`).
    gt_obj_id : (G,) int
        Object id of each GT instance.
    excluded : mapping key -> {obj_id: reason}
        Objects each metric skipped.
    names : mapping obj_id -> str
    options : AUCOptions
    thresholds : mapping obj_id -> float, optional
        Relative-AUC thresholds in metres.

    Returns
    -------
    entries : dict display name -> dict
        ``scores["metrics"]``.
    aucs : dict display name -> AUCResult
        The metrics that have an AUC.
    """
    entries: dict[str, dict] = {}
    aucs: dict[str, AUCResult] = {}
    for k in keys:
        entry, res = metric_summary(k, per_gt[k], gt_obj_id, excluded[k], names, options,
                                    thresholds)
        if res is not None:
            aucs[display_name(k)] = res
        entries[display_name(k)] = entry
    return entries, aucs
