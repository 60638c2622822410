"""PROSAC on synthetic 3D-3D correspondences with known inlier ratios."""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.baselines.prosac import prosac
from u6d_bench.geometry.transforms import random_rotations, rotation_angle


def make_matches(n, inlier_ratio, *, seed, noise_m=0.0005, informative=True):
    """(src, dst, confidence, R, t, is_inlier): outliers are uniform in a 0.3 m cube."""
    rng = np.random.default_rng(seed)
    R = random_rotations(1, rng)[0]
    t = rng.uniform(-0.2, 0.2, 3) + [0, 0, 0.7]
    src = rng.uniform(-0.05, 0.05, (n, 3))
    n_in = int(round(inlier_ratio * n))
    inl = np.zeros(n, bool)
    inl[rng.choice(n, n_in, replace=False)] = True
    dst = src @ R.T + t + rng.normal(0, noise_m, (n, 3))
    dst[~inl] = rng.uniform(-0.15, 0.15, (n - n_in, 3)) + t
    conf = rng.random(n)
    if informative:  # inliers tend to rank higher, as a good matcher's scores do
        conf = conf + 0.6 * inl
    return src, dst, conf, R, t, inl


@pytest.mark.parametrize("ratio", [0.6, 0.3, 0.1])
def test_recovers_pose_and_inliers(ratio):
    src, dst, conf, R, t, inl = make_matches(600, ratio, seed=int(ratio * 100))
    res = prosac(src, dst, conf, 0.003, max_iters=20000, seed=0)
    assert res.success
    assert np.degrees(rotation_angle(res.R @ R.T)) < 1.0
    assert np.linalg.norm(res.t - t) < 0.002
    # a random outlier lands within 3 mm of its true match with tiny probability
    found = res.inliers
    assert (found & inl).sum() >= 0.97 * inl.sum()
    assert (found & ~inl).sum() <= 0.02 * (~inl).sum() + 1


def test_confidence_order_cuts_iterations():
    src, dst, conf, R, t, inl = make_matches(800, 0.15, seed=3)
    guided = prosac(src, dst, conf, 0.003, max_iters=50000, seed=1)
    shuffled = prosac(src, dst, np.zeros(len(src)), 0.003, max_iters=50000, seed=1)
    assert guided.success and shuffled.success
    assert guided.iterations < shuffled.iterations
    # uninformative order = RANSAC: needs about log(0.01) / log(1 - 0.15^3) = 1362 samples
    assert shuffled.iterations > 200


def test_stops_by_maximality_well_before_the_cap():
    src, dst, conf, *_ = make_matches(300, 0.7, seed=4, informative=False)
    res = prosac(src, dst, conf, 0.003, max_iters=100000, seed=0)
    # with 70 % inliers, 99 % confidence needs log(0.01)/log(1-0.343) ~ 11 samples
    assert res.success and res.iterations < 200


def test_no_structure_is_not_a_success():
    rng = np.random.default_rng(0)
    src = rng.uniform(-0.05, 0.05, (400, 3))
    dst = rng.uniform(-0.15, 0.15, (400, 3))
    res = prosac(src, dst, rng.random(400), 0.002, max_iters=3000, seed=0)
    assert not res.success
    assert res.iterations == 3000


def test_deterministic_for_a_seed():
    src, dst, conf, *_ = make_matches(300, 0.3, seed=9)
    a = prosac(src, dst, conf, 0.003, seed=5)
    b = prosac(src, dst, conf, 0.003, seed=5)
    assert a.iterations == b.iterations
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.inliers, b.inliers)


def test_bad_shapes_are_user_errors():
    from u6d_bench.errors import U6DError

    with pytest.raises(U6DError, match="prosac needs"):
        prosac(np.zeros((5, 3)), np.zeros((4, 3)), np.zeros(5), 0.01)
