"""Self-normalized intervals (``--ci-unit sn``): the limit's table against Lobato (2001)
and a fresh simulation, the recursive estimates against rescoring the first t frames
from scratch, the normaliser against partial sums, coverage on correlated frames where
the block bootstrap under-covers, and the intervals and paired tests of a real LM-O
evaluation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.evaluation.test_bootstrap_units import _noisy
from u6d_bench.errors import U6DError
from u6d_bench.evaluation import self_normalized as sn
from u6d_bench.evaluation.bootstrap import (
    Statistic,
    adjust_paired,
    apply_weights,
    attach_intervals,
    evaluate_statistics,
    paired_test,
    prepare_statistics,
    resolve_block_lengths,
)
from u6d_bench.evaluation.evaluate import evaluate
from u6d_bench.evaluation.resampling import resampling_for


def test_the_table_is_lobatos_limit():
    # Lobato (2001), Table 1: 90, 95, 99 %
    for level, published in ((0.90, 28.31), (0.95, 45.40), (0.99, 99.76)):
        assert sn.critical_value(level) == pytest.approx(published, rel=0.015)
    # a fresh, smaller simulation of W(1)^2 / int (W(r) - r W(1))^2 dr agrees
    rng = np.random.default_rng(1)
    steps, paths = 400, 20_000
    walk = np.cumsum(rng.standard_normal((paths, steps)), axis=1) / math.sqrt(steps)
    bridge = walk - np.arange(1, steps + 1) / steps * walk[:, -1:]
    u = walk[:, -1] ** 2 / np.mean(bridge ** 2, axis=1)
    for level in (0.5, 0.9, 0.95):
        assert np.quantile(u, level) == pytest.approx(sn.critical_value(level), rel=0.06)
    assert np.all(np.diff(sn.QUANTILES) > 0) and len(sn.QUANTILES) == len(sn.PROBABILITIES)


def test_p_values_invert_the_table():
    assert sn.p_value(0.0) == 1.0
    assert sn.p_value(sn.critical_value(0.95)) == pytest.approx(0.05)
    assert sn.p_value(sn.critical_value(0.5)) == pytest.approx(0.5)
    ps = [sn.p_value(u) for u in np.linspace(0, 300, 200)]
    assert ps == sorted(ps, reverse=True)
    assert sn.p_value(1e9) == sn.MIN_P  # beyond the table: its bound, never 0
    with pytest.raises(U6DError, match="level"):
        sn.critical_value(0.9999)


def _brute_normaliser(values, n):
    """n^-2 sum_t t^2 (theta_t - theta_n)^2 with theta_t recomputed from the first t
    frames' values by slicing (the obviously correct reference)."""
    est = np.mean(values)
    return sum(t * t * (np.mean(values[:t]) - est) ** 2 for t in range(1, n + 1)) / n ** 2


def test_for_a_mean_the_normaliser_is_the_centred_partial_sums():
    rng = np.random.default_rng(2)
    x = rng.normal(size=57)
    t = sn.prefix_lengths(len(x))
    rec = np.array([x[:k].mean() for k in t])
    norm = sn.normaliser(rec, t, len(x), x.mean())
    s = np.cumsum(x - x.mean())
    assert norm == pytest.approx(float(s @ s) / len(x) ** 2, rel=1e-12)
    assert norm == pytest.approx(_brute_normaliser(x, len(x)), rel=1e-12)


@pytest.mark.parametrize("per_object", [False, True])
def test_recursive_estimates_are_the_scores_on_the_first_frames(per_object):
    """The prefix weights give, for every t, the score of the first t frames: checked
    against scoring the sliced instances (images 0..t-1) from scratch."""
    rng = np.random.default_rng(3)
    n_img = 40
    image = np.repeat(np.arange(n_img), rng.integers(1, 4, n_img))
    g = len(image)
    value, counted = rng.random(g), (rng.random(g) < 0.8).astype(float)
    obj = rng.integers(0, 3, g) if per_object else None
    stat = Statistic(value * counted, counted, obj=obj)
    prep = prepare_statistics({"s": stat}, image, n_img)
    t = sn.prefix_lengths(n_img)
    rec = np.concatenate([apply_weights(prep, W, exact=True)["s"]
                          for W in sn.prefix_weights(n_img, t)])
    for k in t:
        keep = image < k
        sliced = Statistic(stat.value[keep], stat.counted[keep],
                           obj=None if obj is None else obj[keep])
        want = evaluate_statistics({"s": sliced}, image[keep], int(k))["s"]
        np.testing.assert_allclose(rec[k - 1], want, rtol=1e-12, equal_nan=True)


def test_many_frames_use_evenly_spaced_prefixes(monkeypatch):
    t = sn.prefix_lengths(10_000, 2000)
    assert len(t) == 2000 and t[0] == 1 and t[-1] == 10_000 and np.all(np.diff(t) > 0)
    # the scaled sum over the grid approximates the full one
    rng = np.random.default_rng(4)
    x = rng.normal(size=10_000).cumsum() / 100 + rng.normal(size=10_000)
    full_t = sn.prefix_lengths(len(x), len(x))
    c = np.cumsum(x)
    full = sn.normaliser(c[full_t - 1] / full_t, full_t, len(x), x.mean())
    grid = sn.normaliser(c[t - 1] / t, t, len(x), x.mean())
    assert grid == pytest.approx(full, rel=0.01)
    assert sum(len(W) for W in sn.prefix_weights(10_000, t)) == 2000


def test_degenerate_series():
    t = sn.prefix_lengths(30)
    assert sn.normaliser(np.full(30, 2.0), t, 30, 2.0) == 0.0  # nothing varies
    assert sn.half_width(0.0, 30, 0.95) == 0.0
    assert sn.statistic(0.0, 0.0, 30) == 0.0 and sn.p_value(0.0) == 1.0
    assert sn.statistic(1.5, 0.0, 30) == math.inf and sn.p_value(math.inf) == sn.MIN_P
    assert sn.half_width(1.0, 1, 0.95) == math.inf  # one frame: no interval
    # undefined prefixes (nothing counted yet) add nothing
    rec = np.array([np.nan, np.nan, 1.0, 2.0])
    assert sn.normaliser(rec, np.arange(1, 5), 4, 2.0) == pytest.approx(9 / 16)


def test_independent_frames_are_covered():
    rng = np.random.default_rng(11)
    n, hits = 120, 0
    t = sn.prefix_lengths(n)
    for _ in range(1000):
        x = rng.normal(size=n)
        c = np.cumsum(x)
        norm = sn.normaliser(c / t, t, n, x.mean())
        hits += abs(x.mean()) <= sn.half_width(norm, n, 0.95)
    assert 0.93 <= hits / 1000 <= 0.97


def test_correlated_frames_keep_their_coverage_where_blocks_do_not():
    """benchmarks/bench_ci_coverage.py's AR(1) frames (recorded in docs/evaluation.md
    section 8 with 200 runs: block:auto 84.5 %, sn 95 % at rho 0.7)."""
    from benchmarks.bench_ci_coverage import ar1_benchmark, coverage

    res = coverage(lambda rng: ar1_benchmark(rng, 1, 200, 0.7), ["block:auto", "sn"],
                   120, 200, 7)
    c_block, c_sn = res["block:auto"][0], res["sn"][0]
    assert c_sn >= 0.9 and c_sn >= c_block + 0.04, res
    assert res["sn"][1] > res["block:auto"][1]  # the price: wider intervals


@pytest.fixture(scope="module")
def three(lmo_bundle):
    kw = dict(metrics=["ADD"], bop19=True, bop24=True, vsd=False)
    base = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.0, 0), **kw)
    same = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.0, 0), **kw)
    far = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.01, 2), **kw)
    res = resolve_block_lengths(resampling_for(lmo_bundle, 100, 0), base)
    assert res.unit == "sn"  # LM-O's default
    return res, [(ev, attach_intervals(ev, res)) for ev in (base, same, far)]


def test_lmo_intervals_are_self_normalized_for_every_score(three):
    res, evs = three
    ev, reps = evs[2]
    ci = ev.scores["confidence_intervals"]
    assert ci["unit"] == "sn" and "self-normalized" in ci["method"]
    n = res.n_images
    checked = 0
    for group, fields in ci["intervals"].items():
        for field, iv in fields.items():
            assert 0.0 <= iv["low"] <= iv["estimate"] <= iv["high"] <= 100.0
            rec = reps.recursive[(group, field)]
            assert rec[-1] == pytest.approx(iv["estimate"], abs=1e-9)  # all frames
            h = sn.half_width(sn.normaliser(rec, reps.prefixes, n, iv["estimate"]), n, 0.95)
            assert iv["high"] == pytest.approx(min(100.0, iv["estimate"] + h))
            assert iv["low"] == pytest.approx(max(0.0, iv["estimate"] - h))
            checked += 1
    assert ci["intervals"]["bop24"] and ci["intervals"]["bop19"]["AR_MSSD"]  # mAPs too
    assert checked >= 10


def test_lmo_paired_tests(three):
    res, evs = three
    (base, rb), (_, rs), (_, rf) = evs
    tests = adjust_paired({"same - base": paired_test(rs, rb, res),
                           "far - base": paired_test(rf, rb, res)})
    same = tests["same - base"]["differences"]["ADD"]["auc_pooled"]
    assert same["difference"] == 0 and same["p_value"] == 1.0 and not same["significant"]
    far = tests["far - base"]["differences"]["ADD"]["auc_pooled"]
    assert far["difference"] < 0 and far["significant"] and far["p_value"] <= 0.05
    assert far["interval"] == "self-normalized"
    k = ("ADD", "auc_pooled")
    norm = sn.normaliser(rf.recursive[k] - rb.recursive[k], rf.prefixes, res.n_images,
                         far["difference"])
    assert far["p_value"] == pytest.approx(sn.p_value(sn.statistic(far["difference"], norm,
                                                                   res.n_images)))
    assert far["high"] - far["low"] == pytest.approx(
        2 * sn.half_width(norm, res.n_images, 0.95))
    m = tests["far - base"]["differences"]["bop24"]["bop24_mAP_mssd"]
    assert m["interval"] == "self-normalized" and m["p_value"] is not None


def test_an_undefined_score_gets_no_interval():
    """A score with nothing counted (NaN) gets no interval, as the percentile path."""
    from u6d_bench.evaluation.bootstrap import Replicates, confidence_intervals
    from u6d_bench.evaluation.resampling import resample_images, with_block_lengths

    res = with_block_lengths(resample_images(np.zeros(6, int), np.arange(6), 20, 0,
                                             unit="sn"), [1], "fixed for the test")
    t = sn.prefix_lengths(6)
    k = ("ACPD", "auc_pooled")
    reps = Replicates({k: math.nan}, {k: np.full(20, np.nan)}, {k: np.full(6, np.nan)}, t)
    iv = confidence_intervals(None, res, reps=reps)["intervals"]["ACPD"]["auc_pooled"]
    assert iv["low"] is None and iv["high"] is None
