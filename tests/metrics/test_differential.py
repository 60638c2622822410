"""Differential tests: every point metric, compiled path = numpy path = brute force.

Each metric is computed three ways on the same poses and points:

* ``U6D_KERNELS=numba`` (the compiled kernels, whatever the size),
* ``U6D_KERNELS=numpy`` (the vectorised numpy kernels),
* a brute force written here from the metric's definition (loops over poses, all pairs
  of points, every symmetry element; a dense angle grid + bounded refinement for a
  continuous axis, a local search over SO(3) for a sphere).

on hypothesis-generated poses, on degenerate point sets (exact and near-duplicates,
coplanar, collinear, lattices, a single point, 50 m offsets, sub-millimetre objects) and
at ``auto``-mode sizes that select the compiled path (>= 10^6 pose-point pairs).
The tolerances are the exactness claims of docs/metrics.md ("Exactness").
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from u6d_bench.geometry import jit
from u6d_bench.geometry.kdtree import clear_cache
from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis
from u6d_bench.metrics import acpd, add, add_s, iadd, mcpd, mspd, mssd, re, te
from u6d_bench.symmetry.spec import SymmetrySpec

from .conftest import load_points
from .reference import ref_axis_min

pytest.importorskip("numba")

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
#: Relative and absolute (times the points' coordinate scale) agreement, see docs/metrics.md.
RTOL = 1e-10
ATOL = 1e-12


@contextmanager
def kernels(mode: str):
    with mock.patch.dict(os.environ, {jit.ENV_VAR: mode}):
        yield


def both(fn, *args, **kw):
    """(compiled, numpy) results of one call; the ADD-S index is rebuilt for each."""
    out = []
    for mode in ("numba", "numpy"):
        clear_cache()
        with kernels(mode):
            out.append(fn(*args, **kw))
    return out


def coord_scale(pts, *poses) -> float:
    return float(max([1.0, np.abs(pts).max()] + [np.abs(p).max() for p in poses[1::2]]))


# ------------------------------------------------------------------ degenerate point sets
def _rand(rng, n=300, size=0.1):
    return rng.uniform(-size / 2, size / 2, (n, 3))


def _near_dups(eps):
    def make(rng):
        s = _rand(rng)
        return np.concatenate([s, s[:120] + rng.normal(size=(120, 3)) * eps])
    return make


def _clusters(rng, n, k):
    return np.repeat(_rand(rng, n), k, 0) + rng.normal(size=(n * k, 3)) * 1e-11


def _twins(rng, k):
    s = _rand(rng)
    return np.concatenate([s, s[:k] + 1e-12])


def _lattice(rng, n=7, size=0.1):
    ax = np.linspace(-size / 2, size / 2, n)
    return np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)


def _issue_12(rng):
    mm = np.random.default_rng(0).uniform(-50, 50, (400, 3))
    return np.concatenate([mm / 1000.0, mm * 0.001])


POINT_SETS = {
    "random": _rand,
    "LM-O glue": lambda rng: load_points("lmo_obj_000011_glue")[::3],
    "exact duplicates": lambda rng: np.repeat(_rand(rng, 150), 3, axis=0),
    "issue 12 (1 ulp twins)": _issue_12,
    "near duplicates 1e-15 m": _near_dups(1e-15),
    "near duplicates 1e-12 m": _near_dups(1e-12),
    "near duplicates 1e-9 m": _near_dups(1e-9),
    "near duplicates 1e-6 m": _near_dups(1e-6),
    "clusters of 3": lambda rng: _clusters(rng, 100, 3),
    "clusters of 8 (tree)": lambda rng: _clusters(rng, 40, 8),
    "three near twins (brute layer)": lambda rng: _twins(rng, 3),
    "coplanar": lambda rng: np.c_[_rand(rng)[:, :2], np.zeros(300)],
    "collinear": lambda rng: np.outer(rng.uniform(-0.05, 0.05, 200), [0.6, 0.0, 0.8]),
    "plate and apex": lambda rng: np.vstack([np.c_[_rand(rng)[:, :2], np.zeros(300)],
                                             [[0.0, 0.0, 0.02]]]),
    "lattice": _lattice,
    "jittered lattice": lambda rng: _lattice(rng) + rng.normal(size=(343, 3)) * 1e-13,
    "single point": lambda rng: np.array([[0.01, -0.02, 0.03]]),
    "50 m offset": lambda rng: _rand(rng) + [50.0, -50.0, 50.0],
    "50 m offset near duplicates": lambda rng: _near_dups(1e-9)(rng) + [50.0, 0.0, 0.0],
    "sub-millimetre": lambda rng: _rand(rng, size=5e-4),
}


def specs_for(pts):
    """none, C2, a continuous axis, D-inf and a sphere, placed on the points' centre."""
    c = pts.mean(axis=0)
    flip = np.eye(4)
    flip[:3, :3] = rotation_about_axis(np.array([1.0, 0, 0]), np.array(np.pi))
    flip[:3, 3] = c - flip[:3, :3] @ c
    half = np.eye(4)
    half[:3, :3] = rotation_about_axis(np.array([0, 0, 1.0]), np.array(np.pi))
    half[:3, 3] = c - half[:3, :3] @ c
    return {
        "none": SymmetrySpec.none(),
        "C2": SymmetrySpec.finite([half]),
        "C-inf": SymmetrySpec.continuous([0, 0, 1], c),
        "D-inf": SymmetrySpec.continuous([0, 0, 1], c, discrete=[flip]),
        "sphere": SymmetrySpec.sphere(c),
    }


def poses(B, rng, pts):
    """GT poses in front of the camera; estimates from exact to far off (any rotation)."""
    R_g = random_rotations(B, rng)
    t_g = rng.normal(size=(B, 3)) * 0.05 + [0.0, 0.0, 0.8] - np.einsum(
        "bij,j->bi", R_g, pts.mean(axis=0))
    axis = rng.normal(size=(B, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    deg = rng.normal(0, 1, B) * rng.choice([0.0, 1e-4, 2.0, 20.0, 180.0], B)
    R_e = rotation_about_axis(axis, np.radians(deg)) @ R_g
    t_e = t_g + rng.normal(size=(B, 3)) * rng.choice([0.0, 1e-7, 0.005, 0.05], (B, 1))
    return R_e, t_e, R_g, t_g


# ------------------------------------------------------------------ brute force
def _moved(R, t, pts):
    return pts @ R.T + t


def b_add(R_e, t_e, R_g, t_g, pts):
    return np.array([np.linalg.norm(_moved(R_e[b], t_e[b], pts) - _moved(R_g[b], t_g[b], pts),
                                    axis=1).mean() for b in range(len(R_e))])


def b_add_s(R_e, t_e, R_g, t_g, pts):
    out = []
    for b in range(len(R_e)):
        g, e = _moved(R_g[b], t_g[b], pts), _moved(R_e[b], t_e[b], pts)
        d2 = ((g[:, None, :] - e[None, :, :]) ** 2).sum(-1)
        out.append(np.sqrt(d2.min(axis=1)).mean())
    return np.array(out)


def b_set(R_e, t_e, R_g, t_g, pts, Rs, ts, reduce, project=False):
    """min over the elements S of reduce_x || P_e x - P_g S x || (pixels with project)."""
    out = []
    for b in range(len(R_e)):
        e = _moved(R_e[b], t_e[b], pts)
        best = np.inf
        for R_s, t_s in zip(Rs, ts):
            g = _moved(R_g[b] @ R_s, R_g[b] @ t_s + t_g[b], pts)
            if project:
                e2, g2 = e @ K.T, g @ K.T
                d = np.linalg.norm(e2[:, :2] / e2[:, 2:] - g2[:, :2] / g2[:, 2:], axis=1)
            else:
                d = np.linalg.norm(e - g, axis=1)
            best = min(best, float(reduce(d)))
        out.append(best)
    return np.array(out)


def b_sphere(R_e, t_e, R_g, t_g, pts, center, reduce):
    """Local searches over SO(3) (rotation vectors) for min_R reduce_x || P_e x - P_g S_R x ||."""
    rng = np.random.default_rng(0)
    out = []
    for b in range(len(R_e)):
        e = _moved(R_e[b], t_e[b], pts)

        def f(v, b=b, e=e):
            R = Rotation.from_rotvec(v).as_matrix()
            g = _moved(R_g[b] @ R, R_g[b] @ (center - R @ center) + t_g[b], pts)
            return float(reduce(np.linalg.norm(e - g, axis=1)))

        starts = [np.zeros(3)] + list(rng.normal(size=(3, 3)))
        out.append(min(minimize(f, v0, method="Nelder-Mead",
                                options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 4000}).fun
                       for v0 in starts))
    return np.array(out)


def b_re(R_e, R_g, Rs):
    """Angle of R_e (R_g R_s)^T from the chord: ||R_a - R_b||_F = 2 sqrt(2) sin(angle / 2)
    (BOP's arccos of the trace loses ~1e-6 degrees near 0)."""
    out = []
    for b in range(len(R_e)):
        best = np.inf
        for R_s in Rs:
            chord = np.linalg.norm(R_e[b] - R_g[b] @ R_s) / np.sqrt(8.0)
            best = min(best, np.degrees(2 * np.arcsin(min(1.0, chord))))
        out.append(best)
    return np.array(out)


def b_te(t_e, R_g, t_g, ts):
    return np.array([min(np.linalg.norm(t_e[b] - (R_g[b] @ t_s + t_g[b])) for t_s in ts)
                     for b in range(len(t_e))])


def dense_axis_elements(spec, n=720):
    return spec.elements(n)


# ------------------------------------------------------------------ the comparisons
def check_point_metrics(pts, P, spec_names=("none", "C2", "C-inf", "D-inf", "sphere"),
                        brute_rows=None):
    """All three ways for every point metric and symmetry case on one point set."""
    R_e, t_e, R_g, t_g = P
    scale = coord_scale(pts, *P)
    atol = ATOL * scale
    rows = np.arange(len(R_e)) if brute_rows is None else brute_rows
    Q = tuple(p[rows] for p in P)

    def agree(name, got_c, got_n, brute, brute_tol=None, upper=False):
        np.testing.assert_allclose(got_c, got_n, rtol=RTOL, atol=atol,
                                   err_msg=f"{name}: numba/numpy")
        tol = atol + RTOL * np.abs(brute) if brute_tol is None else brute_tol
        for label, got in (("numba", got_c[rows]), ("numpy", got_n[rows])):
            if upper:  # brute is a sampled / local-search upper bound of an exact minimum
                assert (got <= brute + tol).all(), f"{name} {label}: above the brute force"
                low = brute - brute_tol_low(brute, scale)
                assert (got >= low).all(), f"{name} {label}: far below the brute force"
            else:
                err = np.abs(got - brute)
                assert (err <= tol).all(), f"{name} {label}: off the brute force by {err.max()}"

    agree("add", *both(add, *P, pts), b_add(*Q, pts))
    agree("add_s", *both(add_s, *P, pts), b_add_s(*Q, pts))
    agree("re", *both(re, R_e, R_g), b_re(Q[0], Q[2], np.eye(3)[None]))
    agree("te", *both(te, R_e, t_e, R_g, t_g), b_te(Q[1], Q[2], Q[3], np.zeros((1, 3))))
    for sname in spec_names:
        spec = specs_for(pts)[sname]
        Rs, ts = spec.elements(12) if spec.case >= 3 else (spec.R, spec.t)
        if spec.case <= 2:
            agree(f"acpd {sname}", *both(acpd, *P, pts, spec), b_set(*Q, pts, Rs, ts, np.mean))
            agree(f"mcpd {sname}", *both(mcpd, *P, pts, spec), b_set(*Q, pts, Rs, ts, np.max))
            agree(f"iadd {sname}", *both(iadd, *P, pts, spec), b_set(*Q, pts, Rs, ts, np.mean))
        # The sampled variants (continuous axes at n angles) are the same set minimum.
        agree(f"iadd sampled12 {sname}", *both(iadd, *P, pts, spec, continuous_steps=12),
              b_set(*Q, pts, Rs, ts, np.mean))
        agree(f"acpd sampled12 {sname}", *both(acpd, *P, pts, spec, continuous_steps=12),
              b_set(*Q, pts, Rs, ts, np.mean))
        Rb, tb = spec.elements(bop_compat=True)
        agree(f"mssd bop {sname}", *both(mssd, *P, pts, spec, mode="bop"),
              b_set(*Q, pts, Rb, tb, np.max))
        agree(f"mspd bop {sname}", *both(mspd, *P, pts, spec, K, mode="bop"),
              b_set(*Q, pts, Rb, tb, np.max, project=True),
              brute_tol=1e-9 * (1 + np.abs(b_set(*Q, pts, Rb, tb, np.max, project=True))))
        if spec.case <= 2:
            agree(f"re {sname}", *both(re, R_e, R_g, spec), b_re(Q[0], Q[2], Rs))
            agree(f"te {sname}", *both(te, R_e, t_e, R_g, t_g, spec), b_te(Q[1], Q[2], Q[3], ts))
            continue
        # The continuous cases' brute forces are slow: two poses.
        rows, Q = rows[:2], tuple(q[:2] for q in Q)
        if spec.case == 3:
            one = [tuple(q[i] for q in Q) for i in range(len(rows))]
            ref_mean = np.array([ref_axis_min(*p, pts, spec) for p in one])
            ref_max = np.array([ref_axis_min(*p, pts, spec, reduce=np.max) for p in one])
            tol = 1e-9 * float(np.linalg.norm(pts - pts.mean(0), axis=1).max()) + atol
            agree(f"iadd {sname}", *both(iadd, *P, pts, spec), ref_mean, brute_tol=tol, upper=True)
            agree(f"mssd exact {sname}", *both(mssd, *P, pts, spec, mode="exact"), ref_max,
                  brute_tol=tol, upper=True)
            # MSPD over an axis is a careful local search (docs/metrics.md): checked against
            # a 720-angle set, which it may only undercut.
            Rd, td = dense_axis_elements(spec)
            got_c, got_n = both(mspd, *P, pts, spec, K, mode="exact")
            np.testing.assert_allclose(got_c, got_n, rtol=RTOL, atol=1e-9)
            dense = b_set(*Q, pts, Rd, td, np.max, project=True)
            assert (got_c[rows] <= dense + 1e-9).all(), f"mspd exact {sname} above the dense set"
            ang = np.array([b_re(Q[0][i:i + 1], Q[2][i:i + 1], Rd)[0] for i in range(len(rows))])
            assert (re(R_e, R_g, spec)[rows] <= ang + 1e-9).all()
            dt = b_te(Q[1], Q[2], Q[3], td)
            assert (te(R_e, t_e, R_g, t_g, spec)[rows] <= dt + 1e-12).all()
        else:
            if len(pts) < 4 or np.linalg.matrix_rank(pts - pts.mean(0), tol=1e-9) < 3:
                continue  # the centre-distance formula is refused/warned off the hull
            ref_mean = b_sphere(*Q, pts, spec.sphere_center, np.mean)
            ref_max = b_sphere(*Q, pts, spec.sphere_center, np.max)
            tol = 1e-7 * float(np.linalg.norm(pts - pts.mean(0), axis=1).max()) + atol
            agree(f"iadd {sname}", *both(iadd, *P, pts, spec), ref_mean, brute_tol=tol, upper=True)
            agree(f"mssd exact {sname}", *both(mssd, *P, pts, spec, mode="exact"), ref_max,
                  brute_tol=tol, upper=True)


def brute_tol_low(brute, scale):
    """How far below a sampled/local-search upper bound the exact minimum may be."""
    return 1e-6 * (1 + np.abs(brute)) + ATOL * scale


@pytest.mark.parametrize("name", list(POINT_SETS))
def test_degenerate_point_sets(name):
    rng = np.random.default_rng(list(POINT_SETS).index(name))
    pts = POINT_SETS[name](rng)
    P = poses(6, rng, pts)
    P[0][0], P[1][0] = P[2][0], P[3][0]  # one estimate exactly at the ground truth
    specs = ("none", "C2", "C-inf", "D-inf", "sphere")
    if name not in ("random", "50 m offset", "single point", "collinear"):
        specs = ("none", "C2")  # axes and spheres: on the well-spread sets only (slow brute)
    check_point_metrics(pts, P, specs)
    for fn in (add, add_s):  # an exact ground truth scores 0 on every set
        with kernels("numba"):
            clear_cache()
            assert fn(P[2][:1], P[3][:1], P[2][:1], P[3][:1], pts)[0] <= 1e-12 * coord_scale(pts)


def test_issue_12_reproduction():
    pts = _issue_12(None)
    R = np.eye(3)[None]
    tg = np.array([[0, 0, 0.8]])
    te_ = tg + [[0.001, 0, 0]]
    for got in both(add_s, R, te_, R, tg, pts):
        np.testing.assert_allclose(got, [0.001], rtol=1e-12)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), shape=st.sampled_from(sorted(POINT_SETS)),
       spec=st.sampled_from(["none", "C2"]), n_poses=st.integers(1, 8))
def test_hypothesis_poses(seed, shape, spec, n_poses):
    rng = np.random.default_rng(seed)
    pts = POINT_SETS[shape](rng)
    check_point_metrics(pts, poses(n_poses, rng, pts), (spec,))


@pytest.mark.parametrize("spec_name", ["none", "C2", "D-inf"])
def test_auto_mode_at_compiled_sizes(spec_name, glue):
    """>= 10^6 pose-point pairs: ``auto`` picks the compiled kernels; they equal numpy on
    every pose and the brute force on a sample of poses."""
    rng = np.random.default_rng(12)
    pts = glue  # 1000 points
    B = 1000
    assert B * len(pts) >= jit.AUTO_MIN_WORK
    P = poses(B, rng, pts)
    spec = specs_for(pts)[spec_name]
    rows = rng.choice(B, 4, replace=False)
    Q = tuple(p[rows] for p in P)
    calls = {"add": (add, (), b_add(*Q, pts)), "add_s": (add_s, (), b_add_s(*Q, pts))}
    if spec.case <= 2:
        calls["acpd"] = (acpd, (spec,), b_set(*Q, pts, spec.R, spec.t, np.mean))
        calls["mssd"] = (mssd, (spec,), b_set(*Q, pts, spec.R, spec.t, np.max))
    else:
        ref = np.array([ref_axis_min(*(q[i] for q in Q), pts, spec) for i in range(len(rows))])
        calls["iadd"] = (iadd, (spec,), ref)
    for name, (fn, extra, brute) in calls.items():
        clear_cache()
        with kernels("auto"):
            auto = fn(*P, pts, *extra)
        with kernels("numpy"):
            plain = fn(*P, pts, *extra)
        np.testing.assert_allclose(auto, plain, rtol=RTOL, atol=ATOL, err_msg=name)
        if name == "iadd":
            assert (auto[rows] <= brute + 1e-13).all()
            assert (auto[rows] >= brute - 1e-9 * 0.1).all()
        else:
            np.testing.assert_allclose(auto[rows], brute, rtol=RTOL, atol=ATOL, err_msg=name)


def test_walk_graph_layers_cover_every_distinct_point():
    """The layered graph's walked sites and brute-force points are the distinct points."""
    from u6d_bench.geometry.walk import build_walk_graph

    rng = np.random.default_rng(5)
    for name in ("issue 12 (1 ulp twins)", "clusters of 3", "three near twins (brute layer)",
                 "near duplicates 1e-9 m", "random"):
        pts = POINT_SETS[name](rng)
        g = build_walk_graph(pts)
        assert g is not None, name
        got = np.concatenate([g.sites, g.brute])
        np.testing.assert_array_equal(np.unique(got, axis=0), np.unique(pts, axis=0))
        assert len(got) == len(np.unique(pts, axis=0))
        layer = np.repeat(np.arange(g.n_walks), np.diff(g.layer_ptr))
        src = np.repeat(np.arange(len(g.sites)), np.diff(g.ptr))
        assert (layer[src] == layer[g.nb]).all()  # edges stay inside a layer
    assert build_walk_graph(POINT_SETS["clusters of 8 (tree)"](rng)) is None
    assert build_walk_graph(POINT_SETS["three near twins (brute layer)"](rng)).brute.shape == (3, 3)
    for flat in ("coplanar", "collinear", "single point"):
        assert build_walk_graph(POINT_SETS[flat](rng)) is None
