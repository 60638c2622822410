"""Stable poses are canonical: the same scenes for the same seed on every machine.

trimesh returns equally likely resting faces in an order (and each with a turn about the
vertical) that floating-point rounding decides; before canonicalisation the F-block's two
faces swapped between CPUs and the demo's scenes differed.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from u6d_bench.datasets.synth.layout import canonical_stable_poses, stable_poses
from u6d_bench.datasets.synth.objects import get_object, object_ids
from u6d_bench.geometry.transforms import rotation_about_axis


def _perturbed(T, p, rng):
    """The same poses shuffled, each turned about z and shifted on the table, with
    probabilities off by rounding noise."""
    order = rng.permutation(len(p))
    T = np.array(T)[order]
    out = np.empty_like(T)
    for i, Ti in enumerate(T):
        Rz = rotation_about_axis(np.array([0.0, 0.0, 1.0]), rng.uniform(0, 2 * np.pi))
        out[i] = np.eye(4)
        out[i, :3, :3] = Rz @ Ti[:3, :3]
        out[i, :3, 3] = Rz @ Ti[:3, 3] + np.r_[rng.normal(size=2), 0.0]
    return out, np.asarray(p)[order] * (1 + rng.normal(scale=1e-13, size=len(p)))


@pytest.mark.parametrize("obj_id", [13, 14, 18, 19])
def test_canonical_poses_ignore_order_turn_and_noise(obj_id):
    mesh = get_object(obj_id).mesh
    T0, p0 = trimesh.poses.compute_stable_poses(mesh, n_samples=1, sigma=0.0)
    assert np.sum(np.isclose(p0[:, None], p0[None, :]) & ~np.eye(len(p0), dtype=bool)) > 0, \
        "this object should have tied resting faces"
    want_T, want_p = canonical_stable_poses(T0, p0, mesh.vertices)
    rng = np.random.default_rng(obj_id)
    for _ in range(5):
        T, p = canonical_stable_poses(*_perturbed(T0, p0, rng), mesh.vertices)
        np.testing.assert_array_equal(p, want_p)
        np.testing.assert_allclose(T, want_T, atol=1e-9)


def test_canonical_poses_are_the_same_rest():
    """Canonicalising turns and moves a pose, never changes which face rests."""
    mesh = get_object(18).mesh
    T0, p0 = trimesh.poses.compute_stable_poses(mesh, n_samples=1, sigma=0.0)
    T, _ = canonical_stable_poses(T0, p0, mesh.vertices)
    down0 = np.round(-np.asarray(T0)[:, 2, :3], 6)
    down = np.round(-T[:, 2, :3], 6)
    assert sorted(map(tuple, down0)) == sorted(map(tuple, down))
    z = np.einsum("nij,vj->nvi", T[:, :3, :3], mesh.vertices)[..., 2] + T[:, None, 2, 3]
    np.testing.assert_allclose(z.min(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(T[:, :2, 3], 0.0)


def test_reordered_mesh_gives_the_same_poses():
    """A mesh whose faces and vertices come in another order (as another exporter or
    trimesh version writes them) rests in the same canonical poses."""
    mesh = get_object(18).mesh
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(mesh.vertices))
    inv = np.argsort(perm)
    faces = inv[mesh.faces][rng.permutation(len(mesh.faces))]
    other = trimesh.Trimesh(mesh.vertices[perm], faces, process=False)
    a = canonical_stable_poses(*trimesh.poses.compute_stable_poses(mesh, n_samples=1, sigma=0.0),
                               mesh.vertices)
    b = canonical_stable_poses(*trimesh.poses.compute_stable_poses(other, n_samples=1, sigma=0.0),
                               other.vertices)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0], b[0], atol=1e-9)


@pytest.mark.parametrize("obj_id", object_ids("novel"))
def test_tied_poses_come_in_a_fixed_order(obj_id):
    T, p = stable_poses(obj_id)
    down = np.round(-T[:, 2, :3], 4)
    keys = [(-pi, *d) for pi, d in zip(np.round(p, 9), down)]
    assert keys == sorted(keys) or get_object(obj_id).spec.case == 4
