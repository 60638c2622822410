"""Bootstrap intervals over images: exact point values, a textbook case, coverage, pairing."""

import dataclasses

import numpy as np
import pytest

from tests.evaluation.lmo import gt_results
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.bootstrap import (
    Statistic,
    confidence_intervals,
    evaluate_statistics,
    paired_test,
    replicates,
    resample_images,
)
from u6d_bench.metrics.auc import vocap

Z975 = 1.959964


def _noisy(bundle, sigma_m, seed):
    rng = np.random.default_rng(seed)
    r = gt_results(bundle)
    return dataclasses.replace(r, t_m=r.t_m + rng.normal(size=r.t_m.shape) * sigma_m)


@pytest.mark.parametrize("auc", ["relative", "absolute"])
def test_point_estimates_are_the_reported_scores(lmo_bundle, auc):
    r = _noisy(lmo_bundle, 0.01, 0)
    drop = np.arange(len(r.score)) % 7 != 0  # some GT missing
    r = dataclasses.replace(r, **{f.name: getattr(r, f.name)[drop]
                                  for f in dataclasses.fields(r)
                                  if getattr(r, f.name) is not None})
    ev = evaluate(lmo_bundle, r, auc=auc, metrics=["ADD", "ADD-S", "MSSD", "MSPD"],
                  bop19=True, max_threshold_m=0.05)
    res = resample_images(lmo_bundle.gt.scene_id, lmo_bundle.gt.im_id, 50, seed=1)
    point, reps = replicates(ev, res)
    s = ev.scores
    for (group, field), v in point.items():
        ref = (100 * s["bop19"][f"bop19_average_recall_{field[3:].lower()}"]
               if group == "bop19" else s["add_or_add_s"][field]
               if group == "ADD(-S)" else s["metrics"][group][field])
        assert v == pytest.approx(ref, rel=1e-12, abs=1e-9), (group, field)
        assert reps[(group, field)].shape == (50,)
    assert ("bop19", "AR_MSSD") in point and ("ADD", "auc_mean_per_object") in point


def test_resamples_are_seeded_and_count_images(lmo_bundle):
    gt = lmo_bundle.gt
    a = resample_images(gt.scene_id, gt.im_id, 20, seed=3)
    b = resample_images(gt.scene_id, gt.im_id, 20, seed=3)
    c = resample_images(gt.scene_id, gt.im_id, 20, seed=4)
    n_img = len(np.unique(np.stack([gt.scene_id, gt.im_id], 1), axis=0))
    assert a.counts.shape == (20, n_img) and (a.counts.sum(1) == n_img).all()
    assert np.array_equal(a.counts, b.counts) and not np.array_equal(a.counts, c.counts)


def test_vocap_end_term_is_exact_under_resampling():
    # Ties, errors above the threshold, missing (inf): the weighted formula equals the
    # toolbox's VOCap on the explicitly resampled instance list.
    rng = np.random.default_rng(0)
    n_img = 40
    image = np.repeat(np.arange(n_img), 3)
    e = np.round(rng.random(len(image)) * 0.12, 2)
    e[::9] = np.inf
    thr = 0.1
    inside = e <= thr
    stat = {"a": Statistic(np.where(inside, 1 - e / thr, 0.0), np.ones(len(e)),
                           end=np.where(inside, e / thr, 0.0))}
    assert evaluate_statistics(stat, image, n_img)["a"] == pytest.approx(100 * vocap(e, thr))
    res = resample_images(np.zeros(n_img), np.arange(n_img), 30, seed=0)
    got = evaluate_statistics(stat, image, n_img, res.counts)["a"]
    for b in range(30):
        rows = np.concatenate([np.flatnonzero(image == i).repeat(int(c))
                               for i, c in enumerate(res.counts[b])])
        assert got[b] == pytest.approx(100 * vocap(e[rows], thr), abs=1e-3)  # float32 sums


def _mean_interval(values, image, n_img, B, seed):
    stat = {"m": Statistic(values, np.ones(len(values)))}
    res = resample_images(np.zeros(n_img), np.arange(n_img), B, seed)
    reps = evaluate_statistics(stat, image, n_img, res.counts)["m"] / 100.0
    return np.percentile(reps, [2.5, 97.5])


def test_textbook_bernoulli_mean_matches_the_normal_interval():
    # n independent Bernoulli(0.3) instances, one per image: the percentile bootstrap
    # interval of the mean is the Wald interval p +- 1.96 sqrt(p (1 - p) / n) up to
    # Monte Carlo error (B = 4000: the percentile endpoints move by ~2 % of the half-width).
    n = 3000
    x = (np.random.default_rng(5).random(n) < 0.3).astype(float)
    lo, hi = _mean_interval(x, np.arange(n), n, 4000, seed=0)
    p = x.mean()
    half = Z975 * np.sqrt(p * (1 - p) / n)
    assert lo == pytest.approx(p - half, abs=0.08 * half)
    assert hi == pytest.approx(p + half, abs=0.08 * half)


def test_images_not_instances_are_resampled():
    # 400 images x 5 instances sharing an image effect (intra-class correlation 0.8): the
    # interval must be the cluster one, sd(image means) / sqrt(images), not the iid one,
    # which is narrower by the design effect sqrt(1 + (5 - 1) x 0.8) = 2.05.
    rng = np.random.default_rng(2)
    n_img, k = 400, 5
    image = np.repeat(np.arange(n_img), k)
    x = np.repeat(rng.normal(0, np.sqrt(0.8), n_img), k) + rng.normal(0, np.sqrt(0.2), n_img * k)
    lo, hi = _mean_interval(x, image, n_img, 4000, seed=1)
    cluster_half = Z975 * x.reshape(n_img, k).mean(1).std(ddof=1) / np.sqrt(n_img)
    iid_half = Z975 * x.std(ddof=1) / np.sqrt(len(x))
    assert (hi - lo) / 2 == pytest.approx(cluster_half, rel=0.08)
    assert (hi - lo) / 2 > 1.8 * iid_half  # instance resampling would overstate certainty


def test_coverage_by_simulation():
    # 200 synthetic benchmarks (60 images x 1-4 instances, scores Beta(2, 5): true mean
    # 2/7); each gets a 95 % interval from 200 resamples. Coverage c is estimated with
    # binomial standard error sqrt(0.95 x 0.05 / 200) = 1.5 points; the percentile
    # bootstrap also under-covers by ~1 point at 60 images. Band: 95 - 1 +- 3.5 SE,
    # i.e. [88.7, 99.3] % (seeded, so the test is deterministic; docs/evaluation.md
    # records a larger run).
    rng = np.random.default_rng(123)
    true = 2 / 7
    hits = 0
    n_sim = 200
    for s in range(n_sim):
        n_img = 60
        k = rng.integers(1, 5, n_img)
        image = np.repeat(np.arange(n_img), k)
        x = rng.beta(2, 5, len(image))
        lo, hi = _mean_interval(x, image, n_img, 200, seed=s)
        hits += lo <= true <= hi
    assert 0.887 <= hits / n_sim <= 0.993, hits / n_sim


def test_paired_test_detects_a_real_difference_and_calls_equal_files_a_tie(lmo_bundle):
    a = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.008, 0), metrics=["ADD", "ADD-S"])
    b = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.010, 0), metrics=["ADD", "ADD-S"])
    c = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.008, 0), metrics=["ADD", "ADD-S"])
    res = resample_images(lmo_bundle.gt.scene_id, lmo_bundle.gt.im_id, 300, seed=0)
    ra, rb, rc = (replicates(ev, res) for ev in (a, b, c))
    t = paired_test(ra, rb, res)["differences"]["ADD"]["auc_pooled"]
    assert t["difference"] > 0 and t["low"] > 0 and t["significant"] and t["p_value"] < 0.01
    same = paired_test(ra, rc, res)["differences"]["ADD"]["auc_pooled"]
    assert same["difference"] == 0 and not same["significant"]
    # the paired interval is narrower than the two unpaired ones combined
    ci_a = confidence_intervals(a, res, reps=ra)["intervals"]["ADD"]["auc_pooled"]
    ci_b = confidence_intervals(b, res, reps=rb)["intervals"]["ADD"]["auc_pooled"]
    unpaired = np.hypot(ci_a["high"] - ci_a["low"], ci_b["high"] - ci_b["low"])
    assert t["high"] - t["low"] < unpaired
