"""The classical baselines' shared pieces, under the names they have always had here.

They live in their own modules now; this one re-exports every public name so that
``from u6d_bench.baselines.common import prosac`` (and the other imports that docs and
users write) keeps working. New code imports from the homes:

- :mod:`u6d_bench.baselines.scene`: ``SceneOptions``, ``backproject``, ``voxel_downsample``,
  ``estimate_normals``, ``Plane``, ``fit_plane_ransac``, ``remove_plane``,
  ``euclidean_clusters``, ``scene_clusters``, ``candidate_clusters``, and the pose scores
  ``visible_inlier_ratio``, ``scene_fitness``, ``inlier_weight``;
- :mod:`u6d_bench.geometry.registration`: ``kabsch``, ``icp_point_to_plane``;
- :mod:`u6d_bench.baselines.model`: ``ModelCloud``, ``model_cloud``, ``model_clouds``;
- :mod:`u6d_bench.baselines.prosac`: ``ProsacResult``, ``prosac``.
"""

from __future__ import annotations

from u6d_bench.baselines.model import ModelCloud, model_cloud, model_clouds
from u6d_bench.baselines.prosac import ProsacResult, prosac
from u6d_bench.baselines.scene import (
    SCENE_DEFAULTS,
    Plane,
    SceneOptions,
    backproject,
    estimate_normals,
    euclidean_clusters,
    fit_plane_ransac,
    inlier_weight,
    remove_plane,
    scene_fitness,
    visible_inlier_ratio,
    voxel_downsample,
)
from u6d_bench.geometry.registration import icp_point_to_plane, kabsch

__all__ = [
    "SCENE_DEFAULTS",
    "ModelCloud",
    "Plane",
    "ProsacResult",
    "SceneOptions",
    "backproject",
    "estimate_normals",
    "euclidean_clusters",
    "fit_plane_ransac",
    "icp_point_to_plane",
    "inlier_weight",
    "kabsch",
    "model_cloud",
    "model_clouds",
    "prosac",
    "remove_plane",
    "scene_fitness",
    "visible_inlier_ratio",
    "voxel_downsample",
]
