"""block:auto: Politis-White block length (Patton et al.'s circular correction), its closed
forms, its growth with the correlation, degenerate series, and the resamples it drives."""

import dataclasses
import math

import numpy as np
import pytest

from tests.evaluation.lmo import gt_results
from u6d_bench.errors import U6DError
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.block_length import (
    circular_block_length,
    length_from_autocovariances,
    linearised_series,
    pooled_block_lengths,
    scene_block_lengths,
)
from u6d_bench.evaluation.bootstrap import (
    resample_images,
    resampling_for,
    resolve_block_lengths,
    with_block_lengths,
)


def _ar1(rng, n, rho):
    e = rng.normal(size=n)
    u = np.empty(n)
    u[0] = e[0]
    for t in range(1, n):
        u[t] = rho * u[t - 1] + math.sqrt(1.0 - rho * rho) * e[t]
    return u


@pytest.mark.parametrize("rho", [0.3, 0.5, 0.9])
def test_exact_ar1_autocovariances_give_the_closed_form(rho):
    # R(k) = rho^k: G = 2 rho / (1 - rho)^2, g(0) = (1 + rho) / (1 - rho), D = 4/3 g(0)^2,
    # so b = (3/2 (2 rho / (1 - rho^2))^2)^(1/3) n^(1/3); with M = 4000 the flat-top
    # kernel is 1 wherever rho^k is not negligible
    n, m = 1000, 4000
    acv = rho ** np.arange(m + 1)
    want = (1.5 * (2 * rho / (1 - rho * rho)) ** 2) ** (1 / 3) * n ** (1 / 3)
    assert length_from_autocovariances(acv, m, n) == pytest.approx(want, rel=1e-9)


@pytest.mark.parametrize("theta", [0.5, -0.5, 1.0])
def test_exact_ma1_autocovariances_give_the_closed_form(theta):
    # MA(1) x_t = e_t + theta e_(t-1): R(0) = 1 + theta^2, R(1) = theta, else 0;
    # G = 2 |1| theta, g(0) = (1 + theta)^2, b = (3 G^2 / (2 g(0)^2))^(1/3) n^(1/3)
    n = 500
    acv = np.array([1 + theta * theta, theta, 0.0, 0.0, 0.0])
    want = (1.5 * (2 * theta) ** 2 / (1 + theta) ** 4) ** (1 / 3) * n ** (1 / 3)
    assert length_from_autocovariances(acv, 4, n) == pytest.approx(want, rel=1e-12)
    # white noise: G = 0, no block needed
    assert length_from_autocovariances(np.array([1.0, 0, 0, 0, 0]), 4, n) == 0.0
    # a long-run variance of 0 (theta = -1: a differenced series) is not estimable
    assert length_from_autocovariances(np.array([2.0, -1.0, 0, 0, 0]), 4, n) == 0.0


def test_estimate_on_a_long_series_is_near_the_closed_form():
    # n = 20000, rho 0.5: closed form 37.6 frames; the estimate (seeded) within 20 %
    n, rho = 20000, 0.5
    b = circular_block_length(_ar1(np.random.default_rng(1), n, rho))
    want = (1.5 * (2 * rho / (1 - rho * rho)) ** 2) ** (1 / 3) * n ** (1 / 3)
    assert abs(b - want) < 0.2 * want, (b, want)


def test_length_grows_with_the_correlation():
    rng = np.random.default_rng(0)
    med = {rho: float(np.median([circular_block_length(_ar1(rng, 200, rho))
                                 for _ in range(30)]))
           for rho in (0.0, 0.3, 0.6, 0.9)}
    assert med[0.0] <= 3, med  # independent frames: blocks of 1-3 frames
    assert med[0.0] < med[0.3] < med[0.6] < med[0.9], med
    assert med[0.9] >= 4 * med[0.3], med


def test_degenerate_series_get_one_frame():
    assert circular_block_length(np.full(50, 3.0)) == 1  # constant
    assert circular_block_length(np.full(50, 1e9)) == 1  # constant, large (rounding)
    for n in range(4):  # 0-3 frames: nothing to estimate, no block over n / 3
        assert circular_block_length(np.arange(n, dtype=float)) == 1
    assert pooled_block_lengths([]) == []
    assert pooled_block_lengths([np.zeros(0), np.ones(2)]) == [1, 1]


def test_ties_and_smooth_series_stay_within_the_cap():
    # 0/1 hits with long runs (ties everywhere): correlated, a finite length above 1
    hits = np.repeat(np.random.default_rng(2).integers(0, 2, 20), 10).astype(float)
    b = circular_block_length(hits)
    assert 1 < b <= math.ceil(min(3 * math.sqrt(200), 200 / 3))
    # one frame differs from the rest: a valid length, at least 1
    one = np.zeros(100)
    one[37] = 1.0
    assert 1 <= circular_block_length(one) <= 30
    # a short scene pooled with long correlated ones: its n^(1/3) share exceeds the cap
    # ceil(min(3 sqrt 6, 6 / 3)) = 2, which holds
    rng = np.random.default_rng(3)
    b = pooled_block_lengths([_ar1(rng, 300, 0.8), _ar1(rng, 300, 0.8), rng.normal(size=6)])
    assert b[0] >= 10 and b[2] == 2, b


def test_pooled_scenes_scale_with_their_own_length():
    rng = np.random.default_rng(3)
    scenes = [_ar1(rng, 300, 0.8), _ar1(rng, 300, 0.8), _ar1(rng, 40, 0.8), np.ones(3)]
    b = pooled_block_lengths(scenes)
    assert b[3] == 1 and b[2] < b[0] == b[1]  # same dependence, n^(1/3) per scene
    assert b[2] <= math.ceil(40 / 3)
    # a scene's own constant offset does not count as dependence (each centred alone)
    shifted = [s + 100.0 * i for i, s in enumerate(scenes[:2])]
    assert pooled_block_lengths(shifted) == pooled_block_lengths(scenes[:2])


def test_scene_block_lengths_keeps_the_largest_over_scores():
    rng = np.random.default_rng(4)
    frames = [np.arange(200)]
    cor, ind = _ar1(rng, 200, 0.9), rng.normal(size=200)
    both = scene_block_lengths(np.stack([ind, cor], 1), frames)
    assert both == [circular_block_length(cor)] and both[0] > circular_block_length(ind)
    assert scene_block_lengths(cor, frames) == both  # 1-D: one series


def test_linearised_series_of_a_ratio():
    v, c = np.array([1.0, 0.0, 2.0]), np.array([1.0, 1.0, 2.0])
    z = linearised_series(v, c)  # R = 3 / 4
    assert z == pytest.approx([0.25, -0.75, 0.5]) and z.sum() == pytest.approx(0.0)
    assert linearised_series(np.zeros(2), np.zeros(2)) == pytest.approx([0.0, 0.0])


def test_per_scene_lengths_drive_the_block_counts():
    scene_id, im_id = np.repeat([0, 1], [12, 20]), np.r_[np.arange(12), np.arange(20)]
    res = resample_images(scene_id, im_id, 30, 0, unit="block:auto")
    assert res.pending
    with pytest.raises(U6DError, match="not chosen yet"):
        next(res.blocks())
    with pytest.raises(U6DError, match="3 block lengths for 2 scenes"):
        with_block_lengths(res, [1, 2, 3], "why")
    res = with_block_lengths(res, [1, 5], "fixed for the test")
    C = res.counts
    assert (C[:, :12].sum(1) == 12).all() and (C[:, 12:].sum(1) == 20).all()
    # scene 2: 4 circular runs of 5 frames, so every count vector is a sum of such runs
    runs = [np.roll(np.r_[np.ones(5), np.zeros(15)], s) for s in range(20)]
    assert all(np.linalg.matrix_rank(np.vstack(runs + [row])) == np.linalg.matrix_rank(
        np.vstack(runs)) for row in C[:, 12:])
    assert "fixed for the test" in res.reason


def test_resolve_on_an_evaluation_chooses_from_its_frames(lmo_bundle):
    r = gt_results(lmo_bundle)
    shift = np.random.default_rng(5).normal(size=r.t_m.shape) * 0.01  # metres
    ev = evaluate(lmo_bundle, dataclasses.replace(r, t_m=r.t_m + shift), metrics=["ADD"])
    pending = resampling_for(lmo_bundle, 50, 0)
    assert pending.unit == "sn" and pending.pending  # the default: its mAP blocks
    res = resolve_block_lengths(pending, ev)
    assert res.lengths is not None and len(res.lengths) == res.n_scenes == 1
    assert 1 <= res.lengths[0] <= math.ceil(res.n_images / 3)
    assert "Politis & White (2004)" in res.reason and res.reason.startswith("default:")
    assert resolve_block_lengths(res, ev) is res  # resolved once
    fixed = resampling_for(lmo_bundle, 50, 0, "block:7")
    assert resolve_block_lengths(fixed, ev) is fixed  # block:N as asked
