"""Matching estimates to GT instances, per (scene_id, im_id, obj_id), BOP's greedy rule.

1. :func:`candidates`: in each (scene, image, object) group keep the top-n estimates by
   score, n = the group's number of GT instances (BOP's ``n_top = -1``); the others are
   *extra*. Every kept estimate is paired with every GT instance of its group, so a metric
   is evaluated once per pair (one pair per group in single-instance datasets).
2. :func:`assign`: estimates in decreasing score each take the not-yet-matched GT
   instance with the smallest error (threshold-free: the error is the score, so every
   kept estimate is matched). A GT instance left over has error ``inf``.
3. :func:`match_at_threshold`: BOP's own rule for recall at one threshold: an estimate
   only takes a GT instance whose error is below the threshold, and only valid instances
   (visibility filter) can be taken.

Ties in score are broken by the pose itself, so the outcome never depends on row order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from u6d_bench.keys import key_codes


@dataclass(frozen=True, eq=False)
class Candidates:
    """Kept estimates and their (estimate, GT) pairs.

    Attributes
    ----------
    pair_est, pair_gt : (P,) int
        Estimate row and GT row of each pair; pairs are sorted by the estimate's rank.
    pair_group : (P,) int
        Group code of each pair.
    kept : (K,) int
        Estimate rows kept (top-n of their group), in matching order (group, rank).
    rank : (E,) int
        Rank of each estimate inside its group (0 = highest score).
    extra : (E,) bool
        Estimates not kept: beyond the top-n, or for a group without GT.
    group_size : (M,) int
        GT instances per group code.
    gt_group : (G,) int
        Group code of each GT row.
    est_group : (E,) int
        Group code of each estimate row (None where built without it).
    """

    pair_est: np.ndarray
    pair_gt: np.ndarray
    pair_group: np.ndarray
    kept: np.ndarray
    rank: np.ndarray
    extra: np.ndarray
    group_size: np.ndarray
    gt_group: np.ndarray
    est_group: np.ndarray | None = None


def group_codes(gt_keys: np.ndarray, est_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compact codes of (scene, image, object) keys, shared by GT (G, 3) and estimates (E, 3).

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.evaluation.match import group_codes
    >>> gt = np.array([[0, 1, 5], [0, 2, 5]])  # (scene_id, im_id, obj_id)
    >>> est = np.array([[0, 2, 5], [0, 2, 5], [3, 0, 1]])
    >>> [c.tolist() for c in group_codes(gt, est)]
    [[0, 1], [1, 1, 2]]
    """
    gt_code, est_code = key_codes(np.asarray(gt_keys, np.int64).reshape(-1, 3),
                                  np.asarray(est_keys, np.int64).reshape(-1, 3))
    return gt_code, est_code


def estimate_order(group: np.ndarray, score: np.ndarray, tiebreak: np.ndarray) -> np.ndarray:
    """Estimate rows sorted by group, then decreasing score, then the pose (``tiebreak``)."""
    cols = [tiebreak[:, j] for j in range(tiebreak.shape[1] - 1, -1, -1)] if len(tiebreak) else []
    return np.lexsort(cols + [-np.asarray(score, dtype=np.float64), group])


def candidates(
    gt_keys: np.ndarray,
    est_keys: np.ndarray,
    score: np.ndarray,
    tiebreak: np.ndarray | None = None,
    n_top: np.ndarray | None = None,
) -> Candidates:
    """Top-n estimates per group and all their pairs with the group's GT instances.

    Parameters
    ----------
    gt_keys : (G, 3) int
        (scene_id, im_id, obj_id) of each GT instance.
    est_keys : (E, 3) int
        The same for each estimate.
    score : (E,) float
        Higher = more confident.
    tiebreak : (E, k) float, optional
        Values ordering estimates of equal score (e.g. the flattened pose).
    n_top : (G,) int, optional
        Per GT row, 1 if it counts towards its group's n (default: every instance).
        BOP counts only the instances visible enough to be targets.

    Returns
    -------
    Candidates

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.evaluation.match import candidates
    >>> gt = np.array([[0, 0, 5]])                 # one instance of object 5
    >>> est = np.array([[0, 0, 5], [0, 0, 5]])     # two estimates for it
    >>> c = candidates(gt, est, score=np.array([0.2, 0.9]), tiebreak=np.zeros((2, 1)))
    >>> c.kept.tolist(), c.extra.tolist()          # the top-1 by score is kept
    ([1], [True, False])
    """
    gt_group, est_group = group_codes(gt_keys, est_keys)
    E = len(est_group)
    M = int(max(gt_group.max(initial=-1), est_group.max(initial=-1))) + 1
    group_size = np.bincount(gt_group, minlength=M)
    n_keep = group_size if n_top is None else np.bincount(
        gt_group, weights=np.asarray(n_top, dtype=np.float64), minlength=M).astype(np.int64)
    tb = np.zeros((E, 0)) if tiebreak is None else np.asarray(tiebreak, dtype=np.float64)
    order = estimate_order(est_group, score, tb)
    g_sorted = est_group[order]
    first = np.searchsorted(g_sorted, g_sorted, side="left")
    rank = np.empty(E, dtype=np.int64)
    rank[order] = np.arange(E) - first
    keep_sorted = (np.arange(E) - first) < n_keep[g_sorted]
    kept = order[keep_sorted]
    extra = np.ones(E, dtype=bool)
    extra[kept] = False
    # Pairs: each kept estimate with every GT row of its group.
    gt_order = np.argsort(gt_group, kind="stable")
    gt_start = np.searchsorted(gt_group[gt_order], np.arange(M), side="left")
    reps = group_size[est_group[kept]]
    pair_est = np.repeat(kept, reps)
    offs = np.arange(len(pair_est)) - np.repeat(np.cumsum(reps) - reps, reps)
    pair_gt = gt_order[gt_start[est_group[pair_est]] + offs] if len(pair_est) else pair_est
    return Candidates(
        pair_est=pair_est, pair_gt=pair_gt, pair_group=est_group[pair_est], kept=kept,
        rank=rank, extra=extra, group_size=group_size, gt_group=gt_group,
        est_group=est_group,
    )


def assign(
    cand: Candidates, pair_err: np.ndarray, n_gt: int, *, threshold: np.ndarray | None = None,
    gt_valid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one matching in score order, smallest error first.

    Parameters
    ----------
    cand : Candidates
    pair_err : (P,) float
        Error of each pair (any unit; NaN is treated as no match possible).
    n_gt : int
        Number of GT rows.
    threshold : (P,) float, optional
        BOP's rule: a pair can only match if its error is strictly below this.
    gt_valid : (G,) bool, optional
        GT rows that can be matched at all (BOP's visibility filter).

    Returns
    -------
    gt_error : (G,) float
        Error of each GT row's match, ``inf`` where unmatched.
    gt_est : (G,) int
        The matched estimate row, -1 where unmatched.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.evaluation.match import assign, candidates
    >>> gt = np.array([[0, 0, 5], [0, 0, 5]])     # two instances in one image
    >>> est = np.array([[0, 0, 5], [0, 0, 5]])
    >>> c = candidates(gt, est, score=np.array([0.9, 0.8]), tiebreak=np.zeros((2, 1)))
    >>> err = np.array([1.0 if (e, g) in ((0, 0), (1, 1)) else 0.1
    ...                 for e, g in zip(c.pair_est.tolist(), c.pair_gt.tolist())])
    >>> gt_err, gt_est = assign(c, err, 2)         # the best-scored estimate picks first
    >>> gt_err.tolist(), gt_est.tolist()
    ([0.1, 0.1], [1, 0])
    """
    err = np.asarray(pair_err, dtype=np.float64)
    ok = ~np.isnan(err)
    if threshold is not None:
        ok &= err < threshold
    if gt_valid is not None:
        ok &= np.asarray(gt_valid, dtype=bool)[cand.pair_gt] if len(err) else ok
    gt_error = np.full(n_gt, np.inf)
    gt_est = np.full(n_gt, -1, dtype=np.int64)
    size = cand.group_size[cand.pair_group] if len(err) else np.zeros(0, np.int64)
    # Groups of one GT instance (nearly all): at most one kept estimate, one pair.
    single = (size == 1) & ok
    gt_error[cand.pair_gt[single]] = err[single]
    gt_est[cand.pair_gt[single]] = cand.pair_est[single]
    multi = np.flatnonzero(size > 1)
    if len(multi):
        # Pairs are ordered by group then estimate rank: walk each group greedily.
        g = cand.pair_group[multi]
        bounds = np.flatnonzero(np.r_[True, g[1:] != g[:-1], True])
        for a, b in zip(bounds[:-1], bounds[1:]):
            idx = multi[a:b]
            ests = cand.pair_est[idx]
            taken: set[int] = set()
            runs = np.flatnonzero(np.r_[True, ests[1:] != ests[:-1], True])
            for s, t in zip(runs[:-1], runs[1:]):  # one run per estimate, best score first
                free = [r for r in idx[s:t] if ok[r] and int(cand.pair_gt[r]) not in taken]
                if free:
                    r = min(free, key=lambda r: (err[r], cand.pair_gt[r]))
                    gi = int(cand.pair_gt[r])
                    taken.add(gi)
                    gt_error[gi] = err[r]
                    gt_est[gi] = ests[s]
    return gt_error, gt_est


def match_at_threshold(
    cand: Candidates, pair_err: np.ndarray, n_gt: int, threshold: np.ndarray,
    gt_valid: np.ndarray | None = None,
) -> np.ndarray:
    """BOP's matching at one threshold: (G,) bool, which GT rows are correctly matched.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.evaluation.match import candidates, match_at_threshold
    >>> gt = np.array([[0, 0, 5], [0, 1, 5]])
    >>> c = candidates(gt, gt.copy(), score=np.ones(2), tiebreak=np.zeros((2, 1)))
    >>> match_at_threshold(c, np.array([0.01, 0.05]), 2, np.full(2, 0.02)).tolist()
    [True, False]
    """
    gt_error, _ = assign(cand, pair_err, n_gt, threshold=threshold, gt_valid=gt_valid)
    return np.isfinite(gt_error)
