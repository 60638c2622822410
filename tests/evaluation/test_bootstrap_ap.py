"""BOP24's mAP under resampled images: exact against the AP of the resampled file."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.evaluation.lmo import gt_results
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.bootstrap import confidence_intervals, replicates, resample_images
from u6d_bench.evaluation.bootstrap_ap import weighted_ap
from u6d_bench.evaluation.bop24 import calc_ap


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), min_size=0, max_size=30), st.integers(1, 40),
       st.lists(st.integers(0, 3), min_size=30, max_size=30))
def test_weighted_ap_is_the_ap_of_the_repeated_detections(tp, n_gt, reps):
    tp = np.array(tp, bool)
    # weights 1: the protocol's own AP
    if n_gt >= tp.sum():
        got = weighted_ap(tp, np.ones((1, len(tp))), np.array([float(n_gt)]))[0]
        assert got == pytest.approx(calc_ap(tp, n_gt), abs=1e-12)
    # integer weights: each detection repeated in place (its image drawn w times)
    w = np.array(reps[: len(tp)], float)
    rep_tp = np.repeat(tp, w.astype(int))
    n = float(n_gt) * 2
    if len(rep_tp) and n >= rep_tp.sum():
        got = weighted_ap(tp, w[None], np.array([n]))[0]
        assert got == pytest.approx(calc_ap(rep_tp, int(n)), abs=1e-12)


def _noisy(bundle, seed):
    r = gt_results(bundle)
    rng = np.random.default_rng(seed)
    return dataclasses.replace(r, t_m=r.t_m + rng.normal(0, 0.01, r.t_m.shape),
                               score=rng.uniform(size=len(r.score)),
                               line=np.arange(len(r.score)) + 2)


def test_point_estimates_are_the_reported_maps_and_intervals_bracket_them(lmo_bundle):
    r = _noisy(lmo_bundle, 4)
    ev = evaluate(lmo_bundle, r, metrics=["ADD"], bop24=True)
    res = resample_images(lmo_bundle.gt.scene_id, lmo_bundle.gt.im_id, 60, seed=2)
    point, reps = replicates(ev, res)
    for k in ("bop24_mAP_mssd", "bop24_mAP_mssd_mm", "bop24_mAP_mspd", "bop24_mAP",
              "bop25_mAP", "bop25_mAP_mm"):
        assert point[("bop24", k)] == pytest.approx(100 * ev.scores["bop24"][k], abs=1e-9), k
        assert reps[("bop24", k)].shape == (60,)
    ci = confidence_intervals(ev, res, reps=(point, reps))["intervals"]["bop24"]["bop24_mAP"]
    assert ci["low"] <= ci["estimate"] <= ci["high"]


def test_a_drawn_image_twice_equals_scoring_a_file_with_it_twice():
    """Resampling = duplicating images: check against the definition on explicit copies."""
    tp = np.array([1, 0, 1, 1, 0, 0, 1], bool)
    img = np.array([0, 0, 1, 2, 2, 1, 0])
    n_gt_per_image = np.array([2, 1, 2])
    draws = np.array([2, 0, 1])  # image 0 twice, image 1 never, image 2 once
    w = draws[img][None].astype(float)
    got = weighted_ap(tp, w, np.array([float((draws * n_gt_per_image).sum())]))[0]
    explicit = np.repeat(tp, draws[img])
    assert got == pytest.approx(calc_ap(explicit, int((draws * n_gt_per_image).sum())))
