"""VSD (BOP19): against a direct transcription of the toolkit's definition, its laws,
the rendering shortcut (windows) and degenerate inputs."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from u6d_bench.errors import U6DError
from u6d_bench.geometry.render import render_depth
from u6d_bench.metrics.vsd import (
    BOP19_TAUS,
    sphere_projections_overlap,
    vsd,
    vsd_delta_m,
    vsd_from_depth,
)

K = np.array([[70.0, 0.0, 40.3], [0.0, 71.0, 30.6], [0.0, 0.0, 1.0]])
W, H = 80, 60
MESH = trimesh.creation.torus(0.04, 0.015, major_sections=20, minor_sections=10)
DIAM = 0.11


def _reference(depth_test, depth_est, depth_gt, K, delta, taus, diameter):
    """pose_error.vsd + visibility (bop19) written out pixel by pixel, full image."""
    h, w = depth_test.shape
    dist = []
    for d in (depth_test, depth_gt, depth_est):
        out = np.zeros((h, w))
        for y in range(h):
            for x in range(w):
                X = (x - K[0, 2]) / K[0, 0] * d[y, x]
                Y = (y - K[1, 2]) / K[1, 1] * d[y, x]
                out[y, x] = np.sqrt(X * X + Y * Y + d[y, x] ** 2)
        dist.append(out)
    dt, dg, de = dist
    vg = ((dg - dt <= delta) | (dt == 0)) & (dg > 0)
    ve = (((de - dt <= delta) | (dt == 0)) & (de > 0)) | (vg & (de > 0))
    union, inter = vg | ve, vg & ve
    if union.sum() == 0:
        return [1.0] * len(taus)
    dists = np.abs(dg[inter] - de[inter]) / diameter
    return [((dists >= tau).sum() + union.sum() - inter.sum()) / union.sum() for tau in taus]


def _pose(seed, scale=1.0):
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed).as_matrix()
    t = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(0.3, 0.4)])
    return R, t


def _scene(seed):
    """A test depth image: the object in its GT pose in front of a wall, some holes."""
    rng = np.random.default_rng(seed)
    R_g, t_g = _pose(seed)
    d = render_depth(MESH.vertices, MESH.faces, R_g, t_g, K, W, H, fast=False)
    wall = np.full((H, W), 0.45)
    test = np.where(d > 0, d, wall)
    occluder = np.zeros((H, W), bool)
    occluder[: H // 3, : W // 2] = True
    test[occluder] = 0.2  # something in front of the object
    test[rng.uniform(size=(H, W)) < 0.1] = 0.0  # missing depth
    return test, R_g, t_g


@pytest.mark.parametrize("seed", range(6))
def test_equals_the_definition_written_out(seed):
    test, R_g, t_g = _scene(seed)
    rng = np.random.default_rng(100 + seed)
    R_e = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix() @ R_g
    t_e = t_g + rng.normal(0, 0.01, 3)
    d_e = render_depth(MESH.vertices, MESH.faces, R_e, t_e, K, W, H, fast=False)
    d_g = render_depth(MESH.vertices, MESH.faces, R_g, t_g, K, W, H, fast=False)
    ref = _reference(test, d_e, d_g, K, 0.015, BOP19_TAUS, DIAM)
    full = vsd_from_depth(test, d_e, d_g, K, diameter_m=DIAM, delta_m=0.015)
    assert np.abs(full - ref).max() < 1e-15
    win = vsd(R_e, t_e, R_g, t_g, test, K, MESH.vertices, MESH.faces, diameter_m=DIAM,
              fast=False)
    assert np.abs(win - ref).max() < 1e-15
    assert 0 < ref[0] < 1  # the case is not trivial


def test_perfect_estimate_scores_zero_and_a_miss_scores_one():
    test, R_g, t_g = _scene(1)
    e0 = vsd(R_g, t_g, R_g, t_g, test, K, MESH.vertices, MESH.faces, diameter_m=DIAM)
    assert np.array_equal(e0, np.zeros(len(BOP19_TAUS)))
    far = t_g + np.array([0.3, 0, 0])  # off the image
    e1 = vsd(R_g, far, R_g, t_g, test, K, MESH.vertices, MESH.faces, diameter_m=DIAM)
    assert np.array_equal(e1, np.ones(len(BOP19_TAUS)))
    # Neither pose reaches the image: the union is empty, error 1 (the toolkit's rule).
    e2 = vsd(R_g, far, R_g, far, test, K, MESH.vertices, MESH.faces, diameter_m=DIAM)
    assert np.array_equal(e2, np.ones(len(BOP19_TAUS)))


def test_missing_test_depth_counts_as_visible():
    _, R_g, t_g = _scene(2)
    none = np.zeros((H, W))
    behind = np.full((H, W), 0.05)  # a wall in front of everything: nothing visible
    R_e, t_e = R_g, t_g + np.array([0.004, 0, 0])
    a = vsd(R_e, t_e, R_g, t_g, none, K, MESH.vertices, MESH.faces, diameter_m=DIAM)
    b = vsd(R_e, t_e, R_g, t_g, behind, K, MESH.vertices, MESH.faces, diameter_m=DIAM)
    assert 0 < a[0] < 1
    assert np.array_equal(b, np.ones(len(BOP19_TAUS)))  # union empty


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), sigma=st.floats(0.0, 0.05))
def test_laws(seed, sigma):
    test, R_g, t_g = _scene(seed % 7)
    rng = np.random.default_rng(seed)
    R_e = Rotation.from_rotvec(rng.normal(0, 5 * sigma, 3)).as_matrix() @ R_g
    t_e = t_g + rng.normal(0, sigma, 3)
    e = vsd(R_e, t_e, R_g, t_g, test, K, MESH.vertices, MESH.faces, diameter_m=DIAM,
            fast=False)
    assert e.shape == (10,) and ((e >= 0) & (e <= 1)).all()
    assert (np.diff(e) <= 0).all()  # a larger tolerance never costs more
    # Units: scaling the world (mesh, poses, depth, delta, diameter) changes nothing.
    s = 1000.0
    e_mm = vsd(R_e, t_e * s, R_g, t_g * s, test * s, K, MESH.vertices * s, MESH.faces,
               diameter_m=DIAM * s, delta_m=0.015 * s, fast=False)
    assert np.abs(e - e_mm).max() <= 1.0 / 50  # only pixels on a threshold may flip


def test_sphere_shortcut_and_deltas():
    te = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0]])
    tg = np.array([[0.01, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert sphere_projections_overlap(0.05, te, tg).tolist() == [True, False]
    assert vsd_delta_m("itodd") == 0.005 and vsd_delta_m("lmo") == 0.015
    assert BOP19_TAUS == tuple(np.arange(0.05, 0.51, 0.05).tolist())


def test_bad_inputs():
    test, R_g, t_g = _scene(0)
    with pytest.raises(U6DError):
        vsd_from_depth(test, test[:-1], test, K, diameter_m=DIAM)
    with pytest.raises(U6DError):
        vsd_from_depth(test, test, test, K, diameter_m=0.0)
    with pytest.raises(U6DError):
        vsd(R_g, t_g, R_g, t_g, test[0], K, MESH.vertices, MESH.faces, diameter_m=DIAM)
