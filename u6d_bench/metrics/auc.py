"""Area under the accuracy-threshold curve, relative (the paper's) and absolute (VOCap).

Both take one error per GT instance (metres; ``inf`` for a missing or failed estimate,
which stays in the denominator) and the instance's object id.

- Relative: each error is divided by its object's threshold (default 0.5 x the model's
  bounding-box diagonal), and the accuracy curve ``A(x) = P(e / thr <= x)`` is integrated
  exactly over ``[0, 1]``: ``AUC = mean(max(0, 1 - e / thr))``, no step-size error.
- Absolute: the YCB-Video toolbox's ``VOCap`` with a fixed threshold (default 0.1 m),
  reproduced exactly: errors above the threshold are failures and the area is the
  right-endpoint sum over the sorted errors, times 10 (then x 100 for percent).

Pooled: one curve over every instance of every object (the "All objects" figure that
YCB-V papers report). Mean per object: the unweighted mean of the per-object AUCs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from u6d_bench.errors import U6DError


@dataclass(frozen=True, eq=False)
class AUCResult:
    """AUCs in percent and the curves behind them.

    Attributes
    ----------
    kind : str
        "relative" or "absolute".
    pooled : float
        AUC of one curve over all instances, percent.
    mean_per_object : float
        Unweighted mean of ``per_object``, percent.
    per_object : dict[int, float]
        AUC of each object's own curve, percent.
    counts : dict[int, int]
        Number of GT instances per object.
    max_threshold : float
        Upper end of the x axis: 1.0 (relative, normalised) or metres (absolute).
    curve_x, curve_y : (K,) float
        The pooled accuracy curve as step points: accuracy (percent) of errors <= x.
    per_object_curves : dict[int, tuple[ndarray, ndarray]]
        The same per object.
    """

    kind: str
    pooled: float
    mean_per_object: float
    per_object: dict[int, float]
    counts: dict[int, int]
    max_threshold: float
    curve_x: np.ndarray
    curve_y: np.ndarray
    per_object_curves: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def _check(errors, obj_ids) -> tuple[np.ndarray, np.ndarray]:
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    o = np.asarray(obj_ids).reshape(-1)
    if e.shape != o.shape:
        raise U6DError(f"{len(e)} errors but {len(o)} object ids: one id per error is needed")
    if np.isnan(e).any():
        i = int(np.flatnonzero(np.isnan(e))[0])
        raise U6DError(
            f"error {i} (object {o[i]}) is NaN: a metric was given invalid input",
            hint="missing estimates must be inf, not NaN; this is a caller bug.",
        )
    if (e < 0).any():
        raise U6DError("negative pose error: errors are distances and must be >= 0")
    return e, o


def step_curve(x_values: np.ndarray, max_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Accuracy (percent) of ``x_values <= x`` as step points on ``[0, max_x]``.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.metrics.auc import step_curve
    >>> x, y = step_curve(np.array([0.02, 0.01, np.inf]), 0.1)
    >>> x.tolist(), y.round(2).tolist()
    ([0.0, 0.01, 0.02, 0.1], [0.0, 33.33, 66.67, 66.67])
    """
    v = np.sort(np.asarray(x_values, dtype=np.float64))
    n = len(v)
    if n == 0:
        return np.array([0.0, max_x]), np.array([0.0, 0.0])
    xs = np.unique(np.concatenate([[0.0], v[v <= max_x], [max_x]]))
    return xs, np.searchsorted(v, xs, side="right") * 100.0 / n


def relative_auc(
    errors_m, obj_ids, thresholds_m: Mapping[int, float], *, curves: bool = True
) -> AUCResult:
    """Relative AUC (percent): errors normalised by each object's threshold, over [0, 1].

    Parameters
    ----------
    errors_m : (G,) float
        One error per GT instance, metres; ``inf`` for missing.
    obj_ids : (G,) int
        Object id of each instance.
    thresholds_m : mapping obj_id -> float
        The object's threshold in metres (see :func:`auc_thresholds`).

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.metrics.auc import relative_auc
    >>> errors = np.array([0.0, 0.025, np.inf])  # metres; inf = no estimate
    >>> res = relative_auc(errors, np.array([1, 1, 1]), {1: 0.05})
    >>> float(res.pooled)  # mean of max(0, 1 - e / 0.05), percent
    50.0
    """
    e, o = _check(errors_m, obj_ids)
    ids = np.unique(o)
    missing = [int(i) for i in ids if int(i) not in thresholds_m]
    if missing:
        raise U6DError(f"no AUC threshold for objects {missing}", hint="give one per object.")
    thr = np.array([float(thresholds_m[int(i)]) for i in o]) if len(o) else np.zeros(0)
    if len(thr) and not (np.isfinite(thr) & (thr > 0)).all():
        raise U6DError("AUC thresholds must be positive and finite")
    norm = e / thr if len(e) else e
    score = np.clip(1.0 - norm, 0.0, 1.0)
    per_object, counts, per_curves = {}, {}, {}
    for i in ids:
        sel = o == i
        per_object[int(i)] = float(score[sel].mean() * 100.0)
        counts[int(i)] = int(sel.sum())
        if curves:
            per_curves[int(i)] = step_curve(norm[sel], 1.0)
    pooled = float(score.mean() * 100.0) if len(score) else 0.0
    cx, cy = step_curve(norm, 1.0) if curves else (np.zeros(0), np.zeros(0))
    return AUCResult(
        kind="relative",
        pooled=pooled,
        mean_per_object=float(np.mean(list(per_object.values()))) if per_object else 0.0,
        per_object=per_object,
        counts=counts,
        max_threshold=1.0,
        curve_x=cx,
        curve_y=cy,
        per_object_curves=per_curves,
    )


def vocap(errors_m, max_threshold_m: float = 0.1) -> float:
    """The YCB-Video toolbox's ``VOCap`` AUC as a fraction in [0, 1].

    Errors above ``max_threshold_m`` become failures; failures and missing estimates
    (``inf``) stay in the denominator. The area is the toolbox's right-endpoint sum over
    the sorted finite errors, closed at ``max_threshold_m``, divided by ``max_threshold_m``
    (the toolbox's ``* 10`` for 0.1 m).

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.metrics.auc import vocap
    >>> round(vocap(np.array([0.0, 0.05, np.inf]), 0.1), 6)  # right-endpoint sum, as the toolbox
    0.666667
    """
    d = np.asarray(errors_m, dtype=np.float64).reshape(-1).copy()
    n = len(d)
    if n == 0:
        return 0.0
    d[d > max_threshold_m] = np.inf
    d = np.sort(d)
    acc = np.arange(1, n + 1) / n
    fin = np.isfinite(d)
    rec, prec = d[fin], acc[fin]
    if len(rec) == 0:
        return 0.0
    mrec = np.concatenate([[0.0], rec, [max_threshold_m]])
    mpre = np.maximum.accumulate(np.concatenate([[0.0], prec, [prec[-1]]]))
    i = np.flatnonzero(mrec[1:] != mrec[:-1]) + 1
    return float(np.sum((mrec[i] - mrec[i - 1]) * mpre[i]) / max_threshold_m)


def absolute_auc(errors_m, obj_ids, max_threshold_m: float = 0.1, *, curves: bool = True):
    """Absolute AUC (percent) with a fixed threshold in metres: the YCB-V toolbox's VOCap.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.metrics.auc import absolute_auc
    >>> res = absolute_auc(np.array([0.0, 0.05, np.inf]), np.array([1, 1, 2]), 0.1)
    >>> round(res.pooled, 6), {k: round(v, 6) for k, v in res.per_object.items()}
    (66.666667, {1: 100.0, 2: 0.0})
    """
    if not (np.isfinite(max_threshold_m) and max_threshold_m > 0):
        raise U6DError(f"max threshold must be positive, got {max_threshold_m}")
    e, o = _check(errors_m, obj_ids)
    ids = np.unique(o)
    per_object, counts, per_curves = {}, {}, {}
    for i in ids:
        sel = o == i
        per_object[int(i)] = vocap(e[sel], max_threshold_m) * 100.0
        counts[int(i)] = int(sel.sum())
        if curves:
            per_curves[int(i)] = step_curve(e[sel], max_threshold_m)
    cx, cy = step_curve(e, max_threshold_m) if curves else (np.zeros(0), np.zeros(0))
    return AUCResult(
        kind="absolute",
        pooled=vocap(e, max_threshold_m) * 100.0,
        mean_per_object=float(np.mean(list(per_object.values()))) if per_object else 0.0,
        per_object=per_object,
        counts=counts,
        max_threshold=float(max_threshold_m),
        curve_x=cx,
        curve_y=cy,
        per_object_curves=per_curves,
    )


def auc_thresholds(objects: Mapping, kind: str = "box_diagonal", factor: float = 0.5):
    """Per-object relative-AUC thresholds in metres.

    Parameters
    ----------
    objects : mapping obj_id -> ObjectModel
        Anything with ``box_diagonal_m`` and ``diameter_m`` attributes.
    kind : str
        "box_diagonal" (the paper and the authors' code: axis-aligned bounding box of the
        model in its own frame) or "diameter".
    factor : float
        Multiplier (the paper: 0.5).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from u6d_bench.metrics.auc import auc_thresholds
    >>> objects = {1: SimpleNamespace(box_diagonal_m=0.3, diameter_m=0.25)}
    >>> auc_thresholds(objects)  # 0.5 x box diagonal, metres
    {1: 0.15}
    >>> auc_thresholds(objects, "diameter", 0.1)
    {1: 0.025}
    """
    if kind not in ("box_diagonal", "diameter"):
        raise U6DError(f"unknown threshold kind {kind!r}", hint="use box_diagonal or diameter.")
    out = {}
    for obj_id, m in objects.items():
        v = float(m.box_diagonal_m if kind == "box_diagonal" else m.diameter_m)
        if not (np.isfinite(v) and v > 0):
            raise U6DError(f"object has no valid {kind} for the AUC threshold", obj=obj_id)
        out[int(obj_id)] = factor * v
    return out
