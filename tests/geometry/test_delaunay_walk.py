"""ADD-S's compiled Delaunay walk: the exact nearest distances, on awkward point sets too.

Every case is checked against brute force (all pairs) and against the KD-tree path.
"""

from __future__ import annotations

import os
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from tests.metrics.points import load_points
from u6d_bench.errors import U6DError
from u6d_bench.geometry import jit
from u6d_bench.geometry.kdtree import model_index
from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis
from u6d_bench.metrics import add_s

pytest.importorskip("numba")


def brute_add_s(R_e, t_e, R_g, t_g, pts):
    out = []
    for b in range(len(R_e)):
        g = pts @ R_g[b].T + t_g[b]
        e = pts @ R_e[b].T + t_e[b]
        out.append(cdist(g, e).min(axis=1).mean())
    return np.array(out)


def mixed_poses(n, rng):
    """From 1e-6 m / milli-degree errors to half a metre and any rotation."""
    R_g = random_rotations(n, rng)
    t_g = rng.normal(0, 0.3, (n, 3))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    deg = rng.normal(0, 1, n) * rng.choice([1e-3, 2, 20, 180], n)
    R_e = rotation_about_axis(axis, np.radians(deg)) @ R_g
    t_e = t_g + rng.normal(0, 1, (n, 3)) * rng.choice([1e-6, 0.005, 0.05, 0.5], (n, 1))
    return R_e, t_e, R_g, t_g


def _sphere(rng, n=800):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True) * 0.05


def _lattice(rng):
    axis = np.linspace(0.0, 0.1, 9)
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)


def _cube_surface(rng):
    g = _lattice(rng)
    return g[(np.isclose(g, 0) | np.isclose(g, 0.1)).any(axis=1)]


def _duplicates(rng):
    s = _sphere(rng, 400)
    return np.concatenate([s, s, s[:50] + 1e-13])


def _thin_plate(rng):
    return np.c_[rng.uniform(0, 0.1, (600, 2)), rng.choice([0.0, 1e-4], 600)]


def _cylinder(rng):
    a = rng.uniform(0, 2 * np.pi, 800)
    return np.c_[0.03 * np.cos(a), 0.03 * np.sin(a), rng.uniform(0, 0.1, 800)]


def _flat(rng):
    return np.c_[rng.uniform(0, 0.1, (300, 2)), np.zeros(300)]


SHAPES = {
    "co-spherical": _sphere,
    "lattice": _lattice,
    "cube surface lattice": _cube_surface,
    "duplicates and near-duplicates": _duplicates,
    "thin plate": _thin_plate,
    "cylinder": _cylinder,
    "flat (tree fallback)": _flat,
    "six points": lambda rng: rng.normal(size=(6, 3)) * 0.01,
    "LM-O glue": lambda rng: load_points("lmo_obj_000011_glue"),
    "YCB-V tomato soup can": lambda rng: load_points("ycbv_005_tomato_soup_can"),
}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_walk_matches_brute_force_and_tree(shape, monkeypatch):
    rng = np.random.default_rng(sorted(SHAPES).index(shape))
    pts = SHAPES[shape](rng)
    poses = mixed_poses(120, rng)
    monkeypatch.setenv(jit.ENV_VAR, "numba")
    walked = add_s(*poses, pts)
    monkeypatch.setenv(jit.ENV_VAR, "numpy")
    tree = add_s(*poses, pts)
    brute = brute_add_s(*poses, pts)
    np.testing.assert_allclose(walked, brute, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(walked, tree, rtol=1e-12, atol=1e-15)


def test_flat_point_sets_have_no_walk_graph():
    rng = np.random.default_rng(0)
    assert model_index(_flat(rng)).walk_graph is None
    g = model_index(_sphere(rng)).walk_graph
    assert g.n_walks == 1 and len(g.brute) == 0
    assert len(g.ptr) == len(g.sites) + 1 and g.ptr[-1] == len(g.nb)
    np.testing.assert_array_equal(g.nbxyz, g.sites[g.nb])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(5, 60),
       scale=st.sampled_from([1e-4, 0.01, 1.0]))
def test_walk_is_exact_on_random_small_sets(seed, n, scale):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * scale
    # Some points on a common grid, so that ties and degenerate simplices occur.
    pts[: n // 3] = np.round(pts[: n // 3] / scale * 2) * scale / 2
    poses = mixed_poses(20, rng)
    brute = brute_add_s(*poses, pts)
    with mock.patch.dict(os.environ, {jit.ENV_VAR: "numba"}):
        walked = add_s(*poses, pts)
    np.testing.assert_allclose(walked, brute, rtol=1e-12, atol=1e-15)


def test_kernel_switch(monkeypatch):
    monkeypatch.setenv(jit.ENV_VAR, "numpy")
    assert not jit.use_numba()
    monkeypatch.setenv(jit.ENV_VAR, "auto")
    assert jit.use_numba() and jit.use_numba(jit.AUTO_MIN_WORK)
    assert not jit.use_numba(jit.AUTO_MIN_WORK - 1)  # small jobs: not worth loading
    monkeypatch.setenv(jit.ENV_VAR, "numba")
    assert jit.use_numba(1)
    monkeypatch.setenv(jit.ENV_VAR, "fortran")
    with pytest.raises(U6DError, match="U6D_KERNELS"):
        jit.use_numba()
    monkeypatch.setattr(jit, "_numba_ok", False)
    monkeypatch.setenv(jit.ENV_VAR, "numba")
    with pytest.raises(U6DError, match="not installed"):
        jit.use_numba()
    monkeypatch.setenv(jit.ENV_VAR, "auto")
    assert not jit.use_numba()


def test_a_large_job_runs_its_small_calls_compiled(monkeypatch):
    """The start-up is paid per process: inside a declared large job (an evaluation of
    many estimates), calls below the threshold use the kernels too; the declaration
    nests and ends with its block."""
    monkeypatch.setenv(jit.ENV_VAR, "auto")
    small = jit.AUTO_MIN_WORK - 1
    with jit.kernel_job(10):
        assert not jit.use_numba(small)
    with jit.kernel_job(jit.AUTO_MIN_WORK):
        assert jit.use_numba(1)
        with jit.kernel_job(10):  # an inner small job keeps the outer one's size
            assert jit.use_numba(1)
        assert jit.use_numba(1)
    assert not jit.use_numba(small)
    with pytest.raises(ValueError), jit.kernel_job(jit.AUTO_MIN_WORK):
        raise ValueError
    assert not jit.use_numba(small)  # restored after an error too
    monkeypatch.setenv(jit.ENV_VAR, "numpy")
    with jit.kernel_job(jit.AUTO_MIN_WORK):
        assert not jit.use_numba(1)


def test_evaluate_declares_its_job(monkeypatch, lmo_bundle):
    """evaluate() declares estimates x points, so a 1,700-row file runs compiled
    while a 10-row file stays on numpy (tests/cli/test_eval_startup.py)."""
    import importlib

    from tests.evaluation.lmo import gt_results

    ev_mod = importlib.import_module("u6d_bench.evaluation.evaluate")

    seen = []
    real = jit.kernel_job

    def spy(work):
        seen.append(work)
        return real(work)

    monkeypatch.setattr(ev_mod, "kernel_job", spy)
    res = gt_results(lmo_bundle)
    ev_mod.evaluate(lmo_bundle, res, metrics=["ADD"])
    n_points = max(len(o.points) for o in lmo_bundle.objects.values())
    assert seen == [len(res) * n_points]


def test_kernels_compile_without_a_writable_cache(monkeypatch):
    import numba

    real = numba.njit

    def no_cache_location(*args, cache=False, **kw):
        if cache:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x'")
        return real(*args, **kw)

    monkeypatch.setattr(numba, "njit", no_cache_location)

    @jit.njit_cached()
    def twice(x):
        return 2 * x

    assert twice(21) == 42
