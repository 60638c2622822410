"""The join of estimates x GT, and each metric's error on every pair it yields.

:func:`join` groups estimates and GT instances by (scene_id, im_id, obj_id) and keeps,
per group, the top-n estimates by score (n = the group's GT instances,
:mod:`u6d_bench.evaluation.match`); every kept estimate is paired with every GT instance
of its group. :func:`pair_errors` evaluates each metric on those pairs, batched per
object (one call per object and metric over all its pairs, in chunks of ``CHUNK``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.evaluation.match import Candidates, candidates
from u6d_bench.keys import key_codes
from u6d_bench.records import ResultTable

__all__ = ["est_keys", "gt_keys", "join", "pair_errors"]


def gt_keys(gt) -> np.ndarray:
    """(G, 3) int64: (scene_id, im_id, obj_id) of each GT instance."""
    return np.stack([gt.scene_id, gt.im_id, gt.obj_id], 1).astype(np.int64, copy=False)


def est_keys(results: ResultTable) -> np.ndarray:
    """(E, 3) int64: (scene_id, im_id, obj_id) of each estimate."""
    return np.stack([results.scene_id, results.im_id, results.obj_id], 1).astype(
        np.int64, copy=False)


def join(gt_key_rows: np.ndarray, results: ResultTable) -> Candidates:
    """Kept estimates and their (estimate, GT) pairs, group by group.

    Parameters
    ----------
    gt_key_rows : (G, 3) int
        (scene_id, im_id, obj_id) of each GT instance (:func:`gt_keys`).
    results : ResultTable
        The estimates; equal scores are ordered by the pose itself (t, then R), so the
        outcome never depends on the rows' order in the file.

    Returns
    -------
    Candidates
        With ``est_group``, the group code of each estimate (the keys are encoded once).

    Examples
    --------
    >>> from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    >>> from u6d_bench.evaluation.pairs import gt_keys, join
    >>> bundle = toy_bundle()  # a 10 cm cube in 2 images
    >>> cand = join(gt_keys(bundle.gt), toy_estimates())  # image 0 only
    >>> cand.pair_est.tolist(), cand.pair_gt.tolist()
    ([0], [0])
    """
    tiebreak = np.concatenate([results.t_m.reshape(-1, 3), results.R.reshape(-1, 9)], 1)
    return candidates(gt_keys=gt_key_rows, est_keys=est_keys(results), score=results.score,
                      tiebreak=tiebreak)


def _image_rows(images, scene_id: np.ndarray, im_id: np.ndarray) -> np.ndarray:
    """Row of ``images`` (scene_id, im_id) holding each (scene_id, im_id) pair."""
    img_code, code = key_codes(np.stack([images.scene_id, images.im_id], 1),
                               np.stack([scene_id, im_id], 1))
    row = np.full(int(max(img_code.max(initial=-1), code.max(initial=-1))) + 1, -1,
                  dtype=np.int64)
    np.maximum.at(row, img_code, np.arange(len(img_code)))  # a repeated image: its last row
    out = row[code]
    if (out < 0).any():
        i = int(np.flatnonzero(out < 0)[0])
        raise U6DError(f"no camera for scene {int(scene_id[i])} image {int(im_id[i])}",
                       hint="rebuild the bundle: its images table lacks an image its GT uses.")
    return out


def _call(key: str, fn, info, R_e, t_e, R_g, t_g, obj, K, continuous_steps):
    from u6d_bench.metrics.registry import call_metric

    return call_metric(info, fn, R_e, t_e, R_g, t_g, obj.points, obj.spec, K,
                       continuous_steps)


def pair_errors(
    keys: Sequence[str], bundle, results: ResultTable, pair_est: np.ndarray,
    pair_gt: np.ndarray, *, continuous_steps: int | None = None,
    progress: Callable[[int], None] | None = None, timings: dict | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, dict[int, str]]]:
    """Each metric's error on each (estimate, GT) pair, batched per object.

    Returns
    -------
    errors : dict key -> (P,) float
        In the metric's unit (m, px or deg); NaN where the metric is not defined.
    excluded : dict key -> {obj_id: reason}
    """
    # CHUNK lives in evaluate.py (imported here, not at the top: evaluate.py imports this
    # module).
    from u6d_bench.evaluation.evaluate import CHUNK
    from u6d_bench.metrics.registry import display_name, get_metric

    gt = bundle.gt
    gt_R = _proper(gt.R)
    est_R = _proper(results.R)
    obj = gt.obj_id[pair_gt]
    out = {k: np.full(len(pair_est), np.nan) for k in keys}
    excluded: dict[str, dict[int, str]] = {k: {} for k in keys}
    spent = {k: 0.0 for k in keys}
    need_K = any(get_metric(k)[0].needs_K for k in keys)
    K_all = None
    if need_K and len(pair_est):
        idx = _image_rows(bundle.images, gt.scene_id[pair_gt], gt.im_id[pair_gt])
        K_all = bundle.images.K[idx]
    for oid in np.unique(obj):
        o = bundle.objects[int(oid)]
        sel = np.flatnonzero(obj == oid)
        for k in keys:
            info, fn = get_metric(k)
            why = info.unsupported_reason(o.spec, continuous_steps)
            if why is not None:
                excluded[k][int(oid)] = why
                continue
            t0 = time.perf_counter()
            for s in range(0, len(sel), CHUNK):
                part = sel[s : s + CHUNK]
                e, g = pair_est[part], pair_gt[part]
                try:
                    vals = _call(k, fn, info, est_R[e], results.t_m[e], gt_R[g],
                                 gt.t_m[g], o, None if K_all is None else K_all[part],
                                 continuous_steps)
                except U6DError as err:
                    if err.obj is None:
                        err = U6DError(err.message, obj=f"{int(oid)} ({o.name})",
                                       hint=err.hint)
                    raise err from None
                out[k][part] = np.asarray(vals, dtype=np.float64)
                if progress is not None:
                    progress(len(part))
            spent[k] += time.perf_counter() - t0
    if timings is not None:
        timings.update({f"metric {display_name(k)}": v for k, v in spent.items()})
    return out, excluded


def _proper(R: np.ndarray) -> np.ndarray:
    """Rotations re-orthonormalised where rounding left them slightly off (the metrics
    refuse non-rotations; LM-O's GT, rounded to 8 digits, is off by up to ~3e-4)."""
    from u6d_bench.geometry.transforms import orthonormality_error, orthonormalize

    R = np.asarray(R, dtype=np.float64)
    if len(R) == 0:
        return R
    off = orthonormality_error(R) > 1e-9
    if off.any():
        R = R.copy()
        R[off] = orthonormalize(R[off])
    return R
