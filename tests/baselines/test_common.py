"""``baselines.common`` keeps every name it ever had, as the very objects of their new homes
(docs and users import ``u6d_bench.baselines.common.prosac`` and the rest)."""

from __future__ import annotations

import importlib

import pytest

import u6d_bench.baselines.common as common

# the public names of common.py before it was split (issue 15), and where each lives now
HOMES = {
    "SCENE_DEFAULTS": "u6d_bench.baselines.scene",
    "Plane": "u6d_bench.baselines.scene",
    "backproject": "u6d_bench.baselines.scene",
    "voxel_downsample": "u6d_bench.baselines.scene",
    "estimate_normals": "u6d_bench.baselines.scene",
    "fit_plane_ransac": "u6d_bench.baselines.scene",
    "remove_plane": "u6d_bench.baselines.scene",
    "euclidean_clusters": "u6d_bench.baselines.scene",
    "visible_inlier_ratio": "u6d_bench.baselines.scene",
    "scene_fitness": "u6d_bench.baselines.scene",
    "inlier_weight": "u6d_bench.baselines.scene",
    "kabsch": "u6d_bench.geometry.registration",
    "icp_point_to_plane": "u6d_bench.geometry.registration",
    "ModelCloud": "u6d_bench.baselines.model",
    "model_cloud": "u6d_bench.baselines.model",
    "ProsacResult": "u6d_bench.baselines.prosac",
    "prosac": "u6d_bench.baselines.prosac",
}


@pytest.mark.parametrize("name", sorted(HOMES))
def test_old_name_is_the_new_object(name):
    home = importlib.import_module(HOMES[name])
    assert getattr(common, name) is getattr(home, name)
    assert name in common.__all__


def test_names_moved_out_of_dbscan_icp_still_import_from_it():
    from u6d_bench.baselines import dbscan_icp, scene

    for name in ("scene_clusters", "cluster_extent", "candidate_clusters"):
        assert getattr(dbscan_icp, name) is getattr(scene, name)
