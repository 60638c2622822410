"""Kabsch and point-to-plane ICP (geometry.registration), on exact synthetic data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from u6d_bench.geometry.registration import icp_point_to_plane, kabsch
from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis, rotation_angle


@dataclass(frozen=True)
class Oriented:
    """The least an ICP target is (an OrientedCloud): no baselines class needed."""

    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree


def test_kabsch_exact_and_batched():
    rng = np.random.default_rng(1)
    R = random_rotations(5, rng)
    t = rng.normal(size=(5, 3))
    src = rng.normal(size=(5, 20, 3))
    dst = np.einsum("bij,bnj->bni", R, src) + t[:, None]
    Re, te = kabsch(src, dst)
    np.testing.assert_allclose(Re, R, atol=1e-10)
    np.testing.assert_allclose(te, t, atol=1e-10)
    assert np.allclose(np.linalg.det(Re), 1)


def test_kabsch_weights_ignore_the_zero_weight_outliers():
    rng = np.random.default_rng(2)
    R, t = random_rotations(1, rng)[0], np.array([0.1, -0.2, 0.7])
    src = rng.normal(size=(30, 3))
    dst = src @ R.T + t
    dst[:8] = rng.normal(size=(8, 3))  # wrong matches
    w = np.ones(30)
    w[:8] = 0
    Re, te = kabsch(src, dst, w)
    np.testing.assert_allclose(Re, R, atol=1e-10)
    np.testing.assert_allclose(te, t, atol=1e-10)
    assert np.degrees(rotation_angle(kabsch(src, dst)[0] @ R.T)) > 1  # unweighted: off


def test_kabsch_of_a_mirror_image_is_still_a_rotation():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(40, 3))
    Re, _ = kabsch(src, src * [1, 1, -1])  # the best fit would be a reflection
    assert np.isclose(np.linalg.det(Re), 1)
    np.testing.assert_allclose(Re @ Re.T, np.eye(3), atol=1e-12)


def _blob() -> trimesh.Trimesh:
    """An asymmetric convex polytope about 8 cm across (one pose fits it)."""
    rng = np.random.default_rng(7)
    mesh = trimesh.convex.convex_hull(rng.normal(size=(14, 3)) * [0.04, 0.028, 0.018])
    mesh.fix_normals()
    return mesh


def _visible_surface(mesh, R, t, n=6000):
    """Camera-facing surface samples of a posed convex mesh (exact, no rendering)."""
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=0)
    cam = pts @ R.T + t
    nrm = mesh.face_normals[face] @ R.T
    return cam[np.einsum("ni,ni->n", nrm, -cam) > 0]


@pytest.mark.parametrize("angle_deg", [10, 25])
def test_icp_recovers_the_pose_of_a_noise_free_object(angle_deg):
    mesh = _blob()
    pts, face = trimesh.sample.sample_surface(mesh, 1500, seed=1)
    pts = np.asarray(pts)
    model = Oriented(pts, np.asarray(mesh.face_normals[face]), cKDTree(pts))
    rng = np.random.default_rng(4)
    R = rotation_about_axis(rng.normal(size=3), 1.0)
    t = np.array([0.02, -0.01, 0.6])
    scene = _visible_surface(mesh, R, t)
    R0 = rotation_about_axis(rng.normal(size=3), np.radians(angle_deg)) @ R
    t0 = t + [0.01, -0.008, 0.01]
    Re, te, rmse = icp_point_to_plane(
        scene, model, R0[None], t0[None], iterations=50, max_corr_m=(0.03, 0.005)
    )
    assert np.degrees(rotation_angle(Re[0] @ R.T)) < 0.5
    assert np.linalg.norm(te[0] - t) < 0.001
    assert rmse[0] < 0.001


def test_icp_starts_are_independent_and_too_few_points_change_nothing():
    mesh = _blob()
    pts, face = trimesh.sample.sample_surface(mesh, 1500, seed=1)
    pts = np.asarray(pts)
    model = Oriented(pts, np.asarray(mesh.face_normals[face]), cKDTree(pts))
    R, t = np.eye(3), np.array([0.0, 0.0, 0.5])
    scene = _visible_surface(mesh, R, t)
    starts = np.stack([rotation_about_axis([0, 0, 1.0], a) for a in (0.0, 0.1, 3.0)])
    Re, te, rmse = icp_point_to_plane(scene, model, starts, np.tile(t, (3, 1)), iterations=40)
    assert Re.shape == (3, 3, 3) and te.shape == (3, 3) and rmse.shape == (3,)
    assert np.degrees(rotation_angle(Re[0])) < 0.5 and np.degrees(rotation_angle(Re[1])) < 0.5
    for s in range(3):  # the starts do not interact: each as if run alone
        Rs, ts, rs = icp_point_to_plane(scene, model, starts[s], t, iterations=40)
        np.testing.assert_allclose(Rs[0], Re[s], atol=1e-9)
        np.testing.assert_allclose(ts[0], te[s], atol=1e-9)
        np.testing.assert_allclose(rs[0], rmse[s], rtol=1e-9)
    # fewer than 6 scene points: the starts come back unchanged, with no residual
    R5, t5, r5 = icp_point_to_plane(scene[:5], model, starts, np.tile(t, (3, 1)))
    np.testing.assert_array_equal(R5, starts)
    assert np.all(np.isinf(r5))
