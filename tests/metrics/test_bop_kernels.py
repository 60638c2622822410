"""The fast BOP MSSD / MSPD (hull vertices, branch and bound, numba or numpy) against the
toolkit-order slow path and a brute force over every vertex and element, degenerate
inputs included, and the evaluator's near-threshold recomputation.
"""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis
from u6d_bench.metrics import bop_toolkit_order as T
from u6d_bench.metrics.bop_errors import hull_candidates, mspd_set, mssd_set
from u6d_bench.symmetry.formats import bop_symmetry_transformations

K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
ENTRIES = {
    "none": {},
    "C2": {"symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]},
    "axis+flip": {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 15.0, 0]}],
                  "symmetries_discrete": [[1, 0, 0, 0, 0, -1, 0, 30.0, 0, 0, -1, 0, 0, 0, 0, 1]]},
}


def _brute(R_e, t_e, R_g, t_g, pts, Rs, ts, K_cam=None):
    """min over every element of max over every vertex, no pruning, no hull."""
    pe = np.einsum("bij,nj->bni", R_e, pts) + t_e[:, None]
    G = R_g[:, None] @ Rs[None]
    g = np.einsum("bij,kj->bki", R_g, ts) + t_g[:, None]
    pg = np.einsum("bkij,nj->bkni", G, pts) + g[:, :, None]
    if K_cam is None:
        d = np.linalg.norm(pe[:, None] - pg, axis=-1)
    else:
        he = np.einsum("ij,bnj->bni", K_cam, pe)
        hg = np.einsum("ij,bknj->bkni", K_cam, pg)
        d = np.linalg.norm(he[:, None, :, :2] / he[:, None, :, 2:] - hg[..., :2] / hg[..., 2:],
                           axis=-1)
    return d.max(axis=2).min(axis=1)


def _poses(n, seed, raw=True):
    rng = np.random.default_rng(seed)
    R_g = random_rotations(n, seed)
    if raw:  # off orthonormal as BOP's stored GT
        R_g = R_g + rng.normal(scale=2e-3, size=R_g.shape)
    t_g = np.stack([rng.uniform(-80, 80, n), rng.uniform(-60, 60, n), rng.uniform(500, 900, n)], 1)
    R_e = rotation_about_axis(rng.normal(size=(n, 3)), rng.uniform(0, 0.6, n)) @ R_g
    t_e = t_g + rng.normal(scale=10.0, size=(n, 3))
    R_e[: n // 4] = R_g[: n // 4]  # exact rotations: ties between elements and points
    return R_e, t_e, R_g, t_g


def _clouds():
    rng = np.random.default_rng(0)
    blob = rng.normal(size=(200, 3)) * [40.0, 25.0, 15.0]
    cube = np.array([[x, y, z] for x in (-20, 20) for y in (-20, 20) for z in (-20, 20)], float)
    return {
        "blob": blob,
        "duplicates": np.concatenate([blob[:60], blob[:60], blob[:5]]),
        # points on the faces and edges of a cube: nearly coplanar hull facets, ties
        "cube+faces": np.concatenate([cube, rng.uniform(-20, 20, (200, 3)) * [1, 1, 0] + [0, 0, 20],
                                      rng.uniform(-20, 20, (50, 3)) * [1, 0, 0] + [0, 20, 20]]),
        "planar": rng.normal(size=(50, 3)) * [30.0, 20.0, 0.0],
        "collinear": np.outer(rng.normal(size=30), [1.0, 2.0, 3.0]),
        "zero size": np.tile([[3.0, -2.0, 5.0]], (7, 1)),
        "single vertex": np.array([[10.0, 0.0, -4.0]]),
    }


@pytest.fixture(params=["numpy", "numba"])
def kernels(request, monkeypatch):
    if request.param == "numba":
        pytest.importorskip("numba")
        monkeypatch.setattr("u6d_bench.geometry.jit.AUTO_MIN_WORK", 0)
    monkeypatch.setenv("U6D_KERNELS", request.param if request.param == "numpy" else "auto")
    return request.param


@pytest.mark.parametrize("sym", list(ENTRIES))
@pytest.mark.parametrize("cloud", list(_clouds()))
def test_fast_equals_brute_force_and_toolkit_order(kernels, sym, cloud):
    pts = _clouds()[cloud]
    Rs, ts = bop_symmetry_transformations(ENTRIES[sym])
    n = 6 if sym == "axis+flip" else 24
    R_e, t_e, R_g, t_g = _poses(n, hash((sym, cloud)) % 1000)
    scale = 1.0 + np.abs(t_g).max()
    m_fast = mssd_set(R_e, t_e, R_g, t_g, pts, Rs, ts)
    p_fast = mspd_set(R_e, t_e, R_g, t_g, K, pts, Rs, ts)
    np.testing.assert_allclose(m_fast, _brute(R_e, t_e, R_g, t_g, pts, Rs, ts),
                               rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(p_fast, _brute(R_e, t_e, R_g, t_g, pts, Rs, ts, K),
                               rtol=1e-12, atol=1e-9)
    syms = T.symmetry_transformations(ENTRIES[sym], 0.01)
    for i in range(0, n, 3):  # the slow exact path (bit for bit the toolkit's elsewhere)
        assert abs(m_fast[i] - T.mssd_one(R_e[i], t_e[i], R_g[i], t_g[i], pts, syms)) \
            <= 1e-12 * scale
        assert abs(p_fast[i] - T.mspd_one(R_e[i], t_e[i], R_g[i], t_g[i], K, pts, syms)) \
            <= 1e-9 * (1 + p_fast[i])


@pytest.mark.parametrize("cloud", list(_clouds()))
def test_hull_candidates_keep_every_maximum(cloud):
    """The maximum of ||A x + b|| over the candidates is the maximum over all the points,
    for random (not orthonormal) A; and they are a subset of the distinct points."""
    pts = _clouds()[cloud]
    cand = hull_candidates(pts)
    assert len(cand) <= len(np.unique(pts, axis=0))
    assert {tuple(p) for p in cand} <= {tuple(p) for p in pts}
    rng = np.random.default_rng(1)
    A = rng.normal(size=(200, 3, 3))
    b = rng.normal(size=(200, 3)) * 20
    full = np.linalg.norm(np.einsum("bij,nj->bni", A, pts) + b[:, None], axis=-1).max(1)
    hull = np.linalg.norm(np.einsum("bij,nj->bni", A, cand) + b[:, None], axis=-1).max(1)
    np.testing.assert_allclose(hull, full, rtol=1e-14, atol=0)
    if cloud == "blob":
        assert len(cand) < len(pts) / 4  # and the hull does prune


def test_numba_and_numpy_agree_on_continuous_sets(monkeypatch):
    pytest.importorskip("numba")
    pts = _clouds()["blob"]
    Rs, ts = bop_symmetry_transformations(ENTRIES["axis+flip"])
    R_e, t_e, R_g, t_g = _poses(30, 4)
    monkeypatch.setenv("U6D_KERNELS", "numpy")
    a = mssd_set(R_e, t_e, R_g, t_g, pts, Rs, ts), mspd_set(R_e, t_e, R_g, t_g, K, pts, Rs, ts)
    monkeypatch.setenv("U6D_KERNELS", "numba")
    b = mssd_set(R_e, t_e, R_g, t_g, pts, Rs, ts), mspd_set(R_e, t_e, R_g, t_g, K, pts, Rs, ts)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-13, atol=1e-10)


def test_estimate_behind_the_camera_is_not_a_nan():
    """A vertex on the camera plane: the projection divides by zero (inf, not NaN)."""
    pts = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    R = np.eye(3)[None]
    out = mspd_set(R, np.array([[0.0, 0.0, 0.0]]), R, np.array([[0.0, 0.0, 500.0]]), K, pts,
                   np.eye(3)[None], np.zeros((1, 3)))
    assert not np.isnan(out).any()


@pytest.mark.parametrize("cloud", ["blob", "cube+faces"])
def test_hull_candidates_compiled_and_numpy_facet_tests_agree(cloud, monkeypatch):
    """The compiled facet test keeps the same candidates as the numpy one (each computed
    afresh: the memo is emptied), and the memo hands out copies."""
    pytest.importorskip("numba")
    from u6d_bench.metrics import bop_errors

    pts = _clouds()[cloud]
    got = {}
    for mode in ("numpy", "numba"):  # numba: compiled whatever the size
        monkeypatch.setenv("U6D_KERNELS", mode)
        bop_errors._HULLS.clear()
        got[mode] = hull_candidates(pts)
    np.testing.assert_array_equal(got["numba"], got["numpy"])
    first = hull_candidates(pts)
    first[:] = np.nan  # a caller's edit must not reach the memo
    np.testing.assert_array_equal(hull_candidates(pts), got["numpy"])
