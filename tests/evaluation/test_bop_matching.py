"""BOP-mode matching and AP against direct readings of the toolkit's definitions.

(The toolkit itself is run in tests/conformance; these cover many more random cases,
ties in errors and in scores included, without it.)
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from u6d_bench.evaluation.bop import Pairs, greedy_match
from u6d_bench.evaluation.bop24 import calc_ap


def _reference_match(groups, threshold):
    """pose_matching.match_poses, read literally: per group, estimates in order."""
    matched = {}
    for g in groups:
        taken = []
        for est, errs in g["ests"]:
            best_gt, best = -1, threshold
            for gt_id, e in errs:  # GT in scene_gt order
                if g["valid"][gt_id] and gt_id not in taken and e < best:
                    best_gt, best = gt_id, e
            if best_gt >= 0:
                taken.append(best_gt)
                matched[(g["code"], best_gt)] = est
    return matched


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_greedy_match_is_match_poses(data):
    n_groups = data.draw(st.integers(1, 5))
    values = st.sampled_from([0.0, 0.1, 0.2, 0.2, 0.3, 0.5, np.inf])
    groups, pe, pg, pgrp, err, valid_all, sizes = [], [], [], [], [], [], []
    gt_base, est_base = 0, 0
    for code in range(n_groups):
        n_gt = data.draw(st.integers(1, 4))
        n_est = data.draw(st.integers(1, 5))
        valid = data.draw(st.lists(st.booleans(), min_size=n_gt, max_size=n_gt))
        ests = []
        for k in range(n_est):
            errs = [(j, float(data.draw(values))) for j in range(n_gt)]
            ests.append((est_base + k, errs))
            for j, e in errs:
                pe.append(est_base + k)
                pg.append(gt_base + j)
                pgrp.append(code)
                err.append(e)
        groups.append({"code": code, "ests": ests, "valid": valid})
        valid_all += valid
        sizes.append(n_gt)
        gt_base += n_gt
        est_base += n_est
    threshold = data.draw(st.sampled_from([0.15, 0.25, 1.0]))
    pairs = Pairs(est=np.unique(pe), pair_est=np.array(pe), pair_gt=np.array(pg),
                  pair_group=np.array(pgrp), group_n_gt=np.array(sizes))
    err = np.array(err)
    valid_all = np.array(valid_all)
    ok = (err < threshold) & valid_all[pairs.pair_gt]
    gt_est, est_gt = greedy_match(pairs, ok, err, gt_base, est_base)
    ref = _reference_match(groups, threshold)
    offsets = np.cumsum([0] + sizes)
    want = np.full(gt_base, -1)
    for (code, gt_id), est in ref.items():
        want[offsets[code] + gt_id] = est
    np.testing.assert_array_equal(gt_est, want)
    for g, e in enumerate(gt_est):
        if e >= 0:
            assert est_gt[e] == g


def _reference_ap(tp, n_gt):
    """score.calc_ap (COCO interpolation) on the toolkit's cumulative curves."""
    tp = np.asarray(tp, bool)
    tpc, fpc = np.cumsum(tp), np.cumsum(~tp)
    rec = tpc / float(n_gt)
    with np.errstate(invalid="ignore", divide="ignore"):
        pre = tpc / (tpc + fpc)
    pre[~np.isfinite(pre)] = 0.0
    i = np.argsort(rec)
    mrec = np.concatenate(([0], rec[i], [1]))
    mpre = np.concatenate(([0], pre[i], [0]))
    vals = [np.max(mpre[mrec >= rt]) if np.any(mrec >= rt) else 0.0
            for rt in np.linspace(0.0, 1.00, 101, endpoint=True)]
    return np.mean(vals)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.booleans(), max_size=40), st.integers(1, 30))
def test_calc_ap_is_cocos_101_points(tp, n_gt):
    n_gt = max(n_gt, sum(tp))
    assert calc_ap(np.array(tp, bool), n_gt) == _reference_ap(tp, n_gt)
