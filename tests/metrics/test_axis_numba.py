"""The compiled IADD axis search (numba) against the numpy one and the dense-grid reference."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from u6d_bench.geometry.transforms import (
    random_rotations,
    rotation_about_axis,
    rotation_about_line,
)
from u6d_bench.metrics import axis as _axis
from u6d_bench.symmetry.spec import SymmetrySpec

from .conftest import can_specs, random_pairs
from .reference import ref_axis_min

pytest.importorskip("numba")
_axis_numba = importlib.import_module("u6d_bench.metrics._axis_numba")
# The module, not the ``iadd`` function that ``u6d_bench.metrics`` exports under that name.
iadd_mod = importlib.import_module("u6d_bench.metrics.iadd")

#: numba vs numpy after the same polish: rounding only (sums in another order).
RTOL, ATOL = 1e-10, 1e-15


def both(R_e, t_e, R_g, t_g, pts, spec):
    """(compiled, numpy) exact IADD of a case-3 spec, metres."""
    got = iadd_mod.axis_min(R_e, t_e, R_g, t_g, pts, spec, "mean", compiled=True)
    ref = iadd_mod.axis_min(R_e, t_e, R_g, t_g, pts, spec, "mean", compiled=False)
    return got, ref


def cone(n, rng, radius=0.03, height=0.08):
    """Points on a cone's side and base (axis z through the origin), metres."""
    z = height * (1.0 - np.sqrt(rng.random(n)))  # uniform on the side's area
    r = radius * (1.0 - z / height)
    r[: n // 4] = radius * np.sqrt(rng.random(n // 4))  # a quarter on the base disc
    z[: n // 4] = 0.0
    phi = rng.uniform(0.0, 2 * np.pi, n)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def tilted_cone(rng):
    """A cone whose true axis is tilted and misses the origin; its C-inf spec."""
    R0 = random_rotations(1, rng)[0]
    t0 = np.array([0.02, -0.01, 0.03])
    pts = cone(400, rng) @ R0.T + t0
    return pts, SymmetrySpec.continuous(R0[:, 2], t0)


def symmetric_gt(R_g, t_g, spec, theta, k=0):
    """The ground truth moved by the symmetry (turn ``theta`` after element k)."""
    R_c, t_c = rotation_about_line(spec.axis, spec.axis_point, theta)
    R_s = R_c @ spec.R[k]
    t_s = (R_c @ spec.t[k][:, None])[..., 0] + t_c
    return R_g @ R_s, (R_g @ t_s[..., None])[..., 0] + t_g


def check_against_reference(got, R_e, t_e, R_g, t_g, pts, spec, rows):
    # The reference is an upper bound found by sampling + local search; the exact minimum
    # may only be (negligibly) lower, never higher.
    tol = 1e-9 * np.linalg.norm(pts - pts.mean(0), axis=1).max()
    for b in rows:
        ref = ref_axis_min(R_e[b], t_e[b], R_g[b], t_g[b], pts, spec)
        assert ref - tol <= got[b] <= ref + 1e-13


@pytest.mark.parametrize("flip", [False, True])
def test_can_with_and_without_flip(flip, can):
    spec = can_specs(can)[int(flip)]
    pts = can[::2]
    R_e, t_e, R_g, t_g = random_pairs(24, 21)
    R_e[1], t_e[1] = R_g[1], t_g[1]  # exactly at the GT
    if flip:  # close to the flipped GT: the second element holds the minimum
        R_e[2], t_e[2] = symmetric_gt(R_g[2], t_g[2], spec, 0.7, k=1)
        t_e[2] += 0.001
    got, ref = both(R_e, t_e, R_g, t_g, pts, spec)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    assert got[1] < 1e-12
    check_against_reference(got, R_e, t_e, R_g, t_g, pts, spec, range(0, 24, 4))
    if flip:
        check_against_reference(got, R_e, t_e, R_g, t_g, pts, spec, [2])


def test_cone_tilted_axis_off_origin():
    rng = np.random.default_rng(22)
    pts, spec = tilted_cone(rng)
    R_e, t_e, R_g, t_g = random_pairs(16, 23)
    got, ref = both(R_e, t_e, R_g, t_g, pts, spec)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    check_against_reference(got, R_e, t_e, R_g, t_g, pts, spec, range(0, 16, 3))


def test_eggbox_tilted_axis_with_flip(eggbox):
    # A tilted axis that misses the origin, with a flip (geometry only, not the eggbox's
    # real symmetry): every element is live and the two compete.
    a = np.array([0.3, -0.2, 0.9])
    a /= np.linalg.norm(a)
    p = np.array([0.01, -0.02, 0.005])
    n = np.cross(a, [1.0, 0.0, 0.0])
    n /= np.linalg.norm(n)
    flip = np.eye(4)
    flip[:3, :3], flip[:3, 3] = rotation_about_line(n, p, np.pi)
    spec = SymmetrySpec.continuous(a, p, discrete=[flip])
    pts = eggbox[::3]
    R_e, t_e, R_g, t_g = random_pairs(16, 24)
    got, ref = both(R_e, t_e, R_g, t_g, pts, spec)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    check_against_reference(got, R_e, t_e, R_g, t_g, pts, spec, range(0, 16, 4))


@pytest.mark.parametrize("flip", [False, True])
def test_tiny_errors_near_a_symmetric_gt(flip, can):
    spec = can_specs(can)[int(flip)]
    pts = can[::2]
    rng = np.random.default_rng(25)
    B = 12
    R_g = random_rotations(B, rng)
    t_g = rng.normal(size=(B, 3)) * 0.1 + [0.0, 0.0, 0.8]
    k = rng.integers(0, len(spec.R), B)
    R_s = np.empty((B, 3, 3))
    t_s = np.empty((B, 3))
    for b in range(B):  # few poses: the reference construction, not the metric
        R_s[b], t_s[b] = symmetric_gt(R_g[b], t_g[b], spec, rng.uniform(0, 2 * np.pi), k[b])
    eps = 10.0 ** rng.uniform(-9, -6, B)  # 1 nm .. 1 um, and radians
    R_e = rotation_about_axis(rng.normal(size=(B, 3)), eps) @ R_s
    t_e = t_s + rng.normal(size=(B, 3)) * eps[:, None]
    got, ref = both(R_e, t_e, R_g, t_g, pts, spec)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    assert (got < 5 * eps).all()


def test_huge_errors(can):
    spec = can_specs(can)[1]
    pts = can[::2]
    rng = np.random.default_rng(26)
    R_e, t_e, R_g, t_g = random_pairs(8, 27)
    R_e = random_rotations(8, rng)  # unrelated rotations
    t_e[::2] += rng.normal(size=(4, 3)) * 20.0  # tens of metres off
    got, ref = both(R_e, t_e, R_g, t_g, pts, spec)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    check_against_reference(got, R_e, t_e, R_g, t_g, pts, spec, [0, 1, 5])


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 24),
    flip=st.booleans(),
    noise=st.sampled_from([1e-7, 1e-5, 0.01, 0.3, 3.0]),
)
def test_compiled_equals_numpy_and_beats_sampling(seed, n, flip, noise):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * rng.uniform(0.01, 0.1, 3)
    axis = rng.normal(size=3)
    p0 = rng.normal(size=3) * 0.02
    discrete = None
    if flip:  # a half turn about a line through p0, normal to the axis
        m = np.cross(axis, rng.normal(size=3))
        f = np.eye(4)
        f[:3, :3], f[:3, 3] = rotation_about_line(m / np.linalg.norm(m), p0, np.pi)
        discrete = [f]
    spec = SymmetrySpec.continuous(axis, p0, discrete=discrete)
    R_e, t_e, R_g, t_g = random_pairs(4, rng, rot_sigma=noise, t_sigma=noise * 0.05)
    got, ref = both(R_e, t_e, R_g, t_g, pts, spec)
    # Both searches stop once no angle can beat their best by more than tol, on the fast
    # form d^2 = C - 2 P whose rounding ("floor") is ~sqrt(8 eps C) in d. Near that floor
    # (sub-micrometre values, a minimum too sharp for the polish's one Newton step) they
    # may differ by up to tol + floor; well above it, by rounding only.
    tol = iadd_mod.REL_TOL * np.linalg.norm(pts - pts.mean(0), axis=1).max()
    problems, group = iadd_mod.axis_problems(R_e, t_e, R_g, t_g, pts, spec)
    C_max = np.zeros(4)
    np.maximum.at(C_max, group, problems.C.max(axis=1))
    floor = np.sqrt(8 * np.finfo(float).eps * C_max)
    near_floor = np.where(ref < 100 * floor, tol + floor, 0.0)
    assert (np.abs(got - ref) <= RTOL * ref + ATOL + near_floor).all()
    # Exact <= the minimum over any finite subset of the group (the sampled variant).
    sampled = iadd_mod.iadd(R_e, t_e, R_g, t_g, pts, spec, continuous_steps=37)
    assert (got <= sampled + 1e-15 + near_floor).all()


def test_env_var_selects_the_implementation(monkeypatch, can):
    spec = can_specs(can)[0]
    R_e, t_e, R_g, t_g = random_pairs(3, 28)
    calls = []
    real = iadd_mod._axis_mean_min_numba

    def spy(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(iadd_mod, "_axis_mean_min_numba", spy)
    monkeypatch.setenv("U6D_KERNELS", "numpy")
    by_numpy = iadd_mod.iadd(R_e, t_e, R_g, t_g, can, spec)
    assert calls == []
    monkeypatch.setenv("U6D_KERNELS", "numba")
    by_numba = iadd_mod.iadd(R_e, t_e, R_g, t_g, can, spec)
    assert calls == [1]
    np.testing.assert_allclose(by_numba, by_numpy, rtol=RTOL, atol=ATOL)
    # Exact MSSD's max objective stays on numpy.
    monkeypatch.setenv("U6D_KERNELS", "numba")
    iadd_mod.axis_min(R_e, t_e, R_g, t_g, can, spec, "max")
    assert calls == [1]


def test_stack_overflow_falls_back_to_numpy(monkeypatch, can):
    spec = can_specs(can)[1]
    pts = can[::4]
    R_e, t_e, R_g, t_g = random_pairs(6, 29)
    expected = iadd_mod.axis_min(R_e, t_e, R_g, t_g, pts, spec, "mean", compiled=False)
    searched = []
    real = _axis.minimise

    def spy(problems, *args):
        searched.append(len(problems))
        return real(problems, *args)

    # Room for the 4 start intervals only: the first split of any pose overflows.
    monkeypatch.setattr(_axis_numba, "stack_capacity", lambda max_rounds: 5)
    monkeypatch.setattr(_axis, "minimise", spy)
    got = iadd_mod.axis_min(R_e, t_e, R_g, t_g, pts, spec, "mean", compiled=True)
    assert searched and searched[0] > 0  # some poses were redone by numpy
    np.testing.assert_allclose(got, expected, rtol=RTOL, atol=ATOL)


def test_round_cap_warns_like_numpy(monkeypatch, can):
    spec = can_specs(can)[0]
    pts = can[::4]
    R_e, t_e, R_g, t_g = random_pairs(6, 30, spread=False)
    exact = iadd_mod.axis_min(R_e, t_e, R_g, t_g, pts, spec, "mean", compiled=True)
    monkeypatch.setattr(_axis, "MAX_ROUNDS", 1)
    for compiled in (True, False):
        with pytest.warns(UserWarning, match="stopped after 1 rounds .* upper bounds"):
            capped = iadd_mod.axis_min(R_e, t_e, R_g, t_g, pts, spec, "mean", compiled=compiled)
        assert (capped >= exact - 1e-15).all()
