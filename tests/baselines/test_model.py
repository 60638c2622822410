"""baselines.model: an object's ModelCloud (mesh samples or evaluation points) and ICP on it."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from u6d_bench.baselines.model import ModelCloud, model_cloud, model_clouds
from u6d_bench.errors import U6DError
from u6d_bench.geometry.registration import icp_point_to_plane
from u6d_bench.geometry.transforms import rotation_about_axis, rotation_angle

from ._scenes import blob_mesh, object_model


@pytest.mark.parametrize("angle_deg", [10, 25])
def test_icp_on_a_model_cloud_recovers_the_pose(angle_deg):
    """ICP against a ModelCloud (an OrientedCloud), as dbscan-icp runs it: the pose to 0.5
    degree and 1 mm, and the very numbers of ICP against its bare points/normals/tree."""
    mesh = blob_mesh(7)
    pts, face = trimesh.sample.sample_surface(mesh, 1500, seed=1)
    model = ModelCloud.from_points(np.asarray(pts), mesh.face_normals[face])
    rng = np.random.default_rng(4)
    R = rotation_about_axis(rng.normal(size=3), 1.0)
    t = np.array([0.02, -0.01, 0.6])
    scene = np.asarray(trimesh.sample.sample_surface(mesh, 4000, seed=0)[0]) @ R.T + t
    R0 = rotation_about_axis(rng.normal(size=3), np.radians(angle_deg)) @ R
    t0 = t + [0.01, -0.008, 0.01]
    kw = dict(iterations=50, max_corr_m=(0.03, 0.005))
    Re, te, rmse = icp_point_to_plane(scene, model, R0[None], t0[None], **kw)
    assert np.degrees(rotation_angle(Re[0] @ R.T)) < 0.5
    assert np.linalg.norm(te[0] - t) < 0.001
    assert rmse[0] < 0.001
    bare = SimpleNamespace(points=model.points, normals=model.normals, tree=model.tree)
    for a, b in zip((Re, te, rmse), icp_point_to_plane(scene, bare, R0[None], t0[None], **kw)):
        np.testing.assert_array_equal(a, b)


def test_model_cloud_from_the_mesh_or_the_evaluation_points(tmp_path):
    obj = object_model(3, blob_mesh(3), tmp_path)
    m = model_cloud(obj, 500, seed=2)
    assert m.points.shape == m.normals.shape == (500, 3)
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    assert m.diameter_m == obj.diameter_m
    again = model_cloud(obj, 500, seed=2)  # seeded: the same samples
    np.testing.assert_array_equal(again.points, m.points)
    # no mesh: every k-th evaluation point (k spreads n_points over them), PCA normals
    no_mesh = dataclasses.replace(obj, mesh_path=None)
    e = model_cloud(no_mesh, 400)
    np.testing.assert_array_equal(e.points, obj.points[np.linspace(0, 1999, 400).astype(int)])
    np.testing.assert_array_equal(model_cloud(obj, 400, use_mesh=False).points, e.points)
    with pytest.raises(U6DError, match="neither a readable mesh nor evaluation points"):
        model_cloud(dataclasses.replace(no_mesh, points=None))


def test_model_clouds_one_per_object_by_integer_id(tmp_path):
    objs = {np.int64(5): object_model(5, blob_mesh(5), tmp_path),
            2: object_model(2, blob_mesh(2), tmp_path)}
    clouds = model_clouds(objs, 300, seed=1)
    assert list(clouds) == [2, 5] and all(type(k) is int for k in clouds)
    for k, obj in objs.items():  # each as if built alone: no object depends on the others
        np.testing.assert_array_equal(clouds[int(k)].points, model_cloud(obj, 300, seed=1).points)
