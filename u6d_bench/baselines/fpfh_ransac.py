"""``fpfh-ransac``: classical local features in the paper's FCGF slot (needs ``[baselines]``).

Per frame, the same scene segmentation as ``dbscan-icp`` (table plane removed, Euclidean
clusters); then, for every requested object and every cluster whose size fits it:
FPFH descriptors (Rusu et al. 2009, computed by Open3D) on the model and on the
cluster, each cluster point matched to its nearest model descriptor (confidence = 1 -
Lowe's distance ratio), a pose from PROSAC over the matches ordered by confidence
(:func:`~u6d_bench.baselines.prosac.prosac`, seeded), refined by point-to-plane ICP and
scored like ``dbscan-icp``. Open3D is used only for the descriptors, so every random
choice stays ours and the method is deterministic.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from scipy.spatial import cKDTree

from u6d_bench.baselines.base import Estimator
from u6d_bench.baselines.dbscan_icp import assign
from u6d_bench.baselines.model import ModelCloud, model_clouds
from u6d_bench.baselines.prosac import prosac
from u6d_bench.baselines.scene import (
    SCENE_DEFAULTS,
    SceneOptions,
    candidate_clusters,
    estimate_normals,
    scene_clusters,
    scene_fitness,
    visible_inlier_ratio,
    voxel_downsample,
)
from u6d_bench.errors import U6DError
from u6d_bench.geometry.registration import icp_point_to_plane
from u6d_bench.records import Estimate, Frame, ObjectModel


def _open3d():
    try:
        import open3d as o3d
    except ImportError as e:
        raise U6DError(
            f"fpfh-ransac needs open3d ({e})", hint="pip install 'u6d-bench[baselines]'"
        ) from None
    return o3d


def fpfh(points: np.ndarray, normals: np.ndarray, radius_m: float, max_nn: int = 100):
    """FPFH descriptors (N, 33) of points with unit normals (Open3D's implementation)."""
    o3d = _open3d()
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    feat = o3d.pipelines.registration.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=max_nn)
    )
    return np.asarray(feat.data, dtype=np.float64).T.copy()


class FpfhRansac(Estimator):
    """FPFH matches + PROSAC + point-to-plane ICP on each candidate cluster.

    Options: the segmentation ones of ``dbscan-icp`` (``voxel_m``, ``max_depth_m``,
    ``remove_plane``, ``plane_*``, ``cluster_*``, ``min_cluster_points``,
    ``extent_tolerance``, ``min_extent_fraction``, ``oversize_fallback``);
    ``feature_voxel_m`` spacing of the points that get descriptors;
    ``feature_radius`` (x feature_voxel_m) the FPFH radius; ``normal_k`` neighbours
    for scene normals; ``ransac_threshold`` (x feature_voxel_m) PROSAC's inlier
    distance; ``ransac_iterations``; ``icp_iterations``, ``fine_points``,
    ``inlier_threshold_m`` refinement and scoring; ``model_points``.
    """

    name: ClassVar[str] = "fpfh-ransac"
    extras: ClassVar[tuple[str, ...]] = ("baselines",)
    requires: ClassVar[tuple[str, ...]] = ("open3d",)
    defaults: ClassVar[dict[str, Any]] = {
        **SCENE_DEFAULTS,
        "feature_voxel_m": 0.005,
        "feature_radius": 5.0,
        "normal_k": 16,
        "ransac_threshold": 1.5,
        "ransac_iterations": 5000,
        "icp_iterations": 30,
        "fine_points": 2000,
        "inlier_threshold_m": 0.01,
        "model_points": 4000,
    }

    def setup(self, objects: Mapping[int, ObjectModel]) -> None:
        _open3d()
        o = self.options
        self.models = model_clouds(objects, o["model_points"], seed=self.seed)
        self.features: dict[int, tuple[np.ndarray, np.ndarray, cKDTree]] = {
            k: self.model_features(m) for k, m in self.models.items()
        }
        self.scene = SceneOptions.from_options(o)
        self._plane_extent = self.scene.min_table_extent_m(
            m.diameter_m for m in self.models.values()
        )

    def model_features(self, model: ModelCloud) -> tuple[np.ndarray, np.ndarray, cKDTree]:
        """The model's thinned points (``feature_voxel_m``), their FPFH, a tree over those."""
        o = self.options
        pts = voxel_downsample(model.points, o["feature_voxel_m"])
        # normals of the thinned points: those of their nearest dense sample
        nrm = model.normals[model.tree.query(pts)[1]]
        f = fpfh(pts, nrm, o["feature_radius"] * o["feature_voxel_m"])
        return pts, f, cKDTree(f)

    def feature_pose(self, points: np.ndarray, obj_id: int, rng, normals=None):
        """PROSAC pose (model -> camera) of object ``obj_id`` from FPFH matches.

        Parameters
        ----------
        points : (N, 3) float
            Scene points of one segment, camera frame, metres (thinned here).
        obj_id : int
        rng : Generator or int
        normals : (N, 3) float, optional
            Their normals (default: PCA normals facing the camera).

        Returns
        -------
        ProsacResult or None (too few points)
        """
        o = self.options
        mpts, _, mtree = self.features[obj_id]
        spts, inv = voxel_downsample(points, o["feature_voxel_m"], return_inverse=True)
        if len(spts) < 10:
            return None
        if normals is None:
            snrm = estimate_normals(spts, o["normal_k"], viewpoint=np.zeros(3))
        else:
            snrm = np.zeros_like(spts)
            np.add.at(snrm, inv, normals)
            snrm /= np.maximum(np.linalg.norm(snrm, axis=1, keepdims=True), 1e-12)
        sf = fpfh(spts, snrm, o["feature_radius"] * o["feature_voxel_m"])
        d, j = mtree.query(sf, k=2)
        conf = 1.0 - d[:, 0] / np.maximum(d[:, 1], 1e-12)
        return prosac(
            mpts[j[:, 0]],
            spts,
            conf,
            o["ransac_threshold"] * o["feature_voxel_m"],
            max_iters=o["ransac_iterations"],
            seed=rng,
        )

    def _register(self, cluster, raw, obj_id, depth_m, K, rng):
        o = self.options
        model = self.models[obj_id]
        res = self.feature_pose(cluster, obj_id, rng)
        if res is None or not res.success:
            return None
        fine = raw
        if len(raw) > o["fine_points"]:
            fine = raw[np.sort(rng.choice(len(raw), o["fine_points"], replace=False))]
        thr = o["inlier_threshold_m"]
        R, t, _ = icp_point_to_plane(
            fine,
            model,
            res.R[None],
            res.t[None],
            iterations=o["icp_iterations"],
            max_corr_m=(3 * thr, thr),
        )
        score = visible_inlier_ratio(model, R, t, depth_m, K, thr) * scene_fitness(
            fine, model, R, t, thr
        )
        return R[0], t[0], float(score[0])

    def estimate(
        self,
        frame: Frame,
        rgb: np.ndarray | None,
        depth_m: np.ndarray,
        obj_ids: Sequence[int],
        masks: Mapping[int, np.ndarray] | None = None,
    ) -> list[Estimate]:
        rng = self.frame_rng(frame)
        K = np.asarray(frame.K, dtype=np.float64)
        clusters = scene_clusters(depth_m, K, self.scene, rng, None, self._plane_extent)
        cands = []
        for o in [int(i) for i in dict.fromkeys(obj_ids)]:
            model = self.models.get(o)
            if model is None:
                continue
            for ci in candidate_clusters(clusters, model.diameter_m, self.scene):
                cluster, raw = clusters[ci]
                found = self._register(cluster, raw, o, depth_m, K, rng)
                if found is not None:
                    cands.append((found[2], o, ("scene", ci), found[0], found[1]))
        return [
            Estimate(frame.scene_id, frame.im_id, o, float(s), R, t)
            for o, (s, R, t) in sorted(assign(cands).items())
        ]
