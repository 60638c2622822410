"""``dbscan-icp``: the paper's "ICP + DBSCAN" baseline, on numpy and scipy only.

Per frame: back-project the depth image, thin it on a voxel grid, remove the table plane
(RANSAC), split the rest into Euclidean clusters (DBSCAN semantics), and for every
requested object try each cluster whose size fits the model: multi-start point-to-plane
ICP from the cluster's centroid, scored by how much of the model's visible surface the
depth image confirms times the fraction of the cluster the model explains. Clusters are
shared out among the objects to maximise the total score (one object per cluster), and
each object gets the pose found on its cluster.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from u6d_bench.baselines.base import Estimator
from u6d_bench.baselines.model import ModelCloud, model_clouds
from u6d_bench.baselines.scene import (
    SCENE_DEFAULTS,
    SceneOptions,
    candidate_clusters,
    cluster_extent,
    scene_clusters,
    scene_fitness,
    visible_inlier_ratio,
)
from u6d_bench.baselines.segments import Segment, mask_of_points
from u6d_bench.geometry.registration import icp_point_to_plane
from u6d_bench.geometry.transforms import random_rotations
from u6d_bench.records import Estimate, Frame, ObjectModel

# scene_clusters, cluster_extent and candidate_clusters were defined here before
# baselines.scene gathered the scene preparation: importable from here still.
__all__ = [
    "DbscanIcp",
    "assign",
    "candidate_clusters",
    "cluster_extent",
    "register_cluster",
    "scene_clusters",
]


def register_cluster(
    cluster: np.ndarray,
    raw: np.ndarray,
    model: ModelCloud,
    depth_m: np.ndarray,
    K: np.ndarray,
    starts: np.ndarray,
    opts: Mapping[str, Any],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Best pose of ``model`` on a cluster: coarse multi-start ICP on its voxel centroids
    ``cluster``, then the top few refined on its full-resolution points ``raw``.

    Returns
    -------
    R (3, 3), t (3,), score in [0, 1]
    """
    centroid = cluster.mean(axis=0)
    ray = centroid / max(np.linalg.norm(centroid), 1e-9)
    # the visible surface's centroid lies in front of the object's centre
    target_center = centroid + opts["center_offset"] * model.diameter_m * ray
    R0 = starts
    t0 = target_center[None, :] - np.einsum("sij,j->si", R0, model.center)
    coarse = cluster
    if len(cluster) > opts["coarse_points"]:
        coarse = cluster[np.sort(rng.choice(len(cluster), opts["coarse_points"], replace=False))]
    thr = opts["inlier_threshold_m"]
    wide = max(0.5 * model.diameter_m, 3 * thr)
    R1, t1, _ = icp_point_to_plane(
        coarse, model, R0, t0, iterations=opts["coarse_iterations"], max_corr_m=(wide, 2 * thr)
    )
    score1 = visible_inlier_ratio(model, R1, t1, depth_m, K, thr) * scene_fitness(
        coarse, model, R1, t1, thr
    )
    top = np.argsort(-score1, kind="stable")[: opts["refine_top"]]
    fine = raw
    if len(raw) > opts["fine_points"]:
        fine = raw[np.sort(rng.choice(len(raw), opts["fine_points"], replace=False))]
    R2, t2, _ = icp_point_to_plane(
        fine,
        model,
        R1[top],
        t1[top],
        iterations=opts["fine_iterations"],
        max_corr_m=(2 * thr, thr),
    )
    score2 = visible_inlier_ratio(model, R2, t2, depth_m, K, thr) * scene_fitness(
        fine, model, R2, t2, thr
    )
    b = int(np.argmax(score2))
    return R2[b], t2[b], float(score2[b])


def assign(cands) -> dict[int, tuple[float, np.ndarray, np.ndarray]]:
    """One pose per object: clusters shared out to maximise the total score.

    ``cands``: (score, obj_id, cluster key, R, t). Each cluster goes to at most one object
    (a linear assignment over the score matrix); an object left without a cluster (more
    objects than fitting clusters) keeps its best candidate anyway.
    """
    from scipy.optimize import linear_sum_assignment

    if not cands:
        return {}
    objs = sorted({c[1] for c in cands})
    keys = sorted({c[2] for c in cands})
    score = np.zeros((len(objs), len(keys)))
    best: dict[tuple[int, tuple], tuple] = {}
    for sc, o, key, R, t in cands:
        i, j = objs.index(o), keys.index(key)
        score[i, j] = sc
        best[(o, key)] = (sc, R, t)
    chosen = {}
    rows, cols = linear_sum_assignment(score, maximize=True)
    for i, j in zip(rows, cols):
        if (objs[i], keys[j]) in best:
            chosen[objs[i]] = best[(objs[i], keys[j])]
    for sc, o, _, R, t in sorted(cands, key=lambda c: (-c[0], c[1], c[2])):
        if o not in chosen:
            chosen[o] = (sc, R, t)
    return chosen


class DbscanIcp(Estimator):
    """Table removal + DBSCAN clusters + multi-start point-to-plane ICP (core deps only).

    Options (see ``docs/baselines.md`` for where each value comes from):
    ``voxel_m`` grid of the thinned cloud; ``max_depth_m`` farthest depth used;
    ``remove_plane``, ``plane_threshold_m``, ``plane_min_fraction``, ``plane_iterations``,
    ``plane_min_extent`` (x the largest model diameter), ``plane_min_image_fraction``
    (of the image diagonal) the table RANSAC;
    ``cluster_eps_m``, ``cluster_min_samples``, ``min_cluster_points`` the DBSCAN;
    ``extent_tolerance``, ``min_extent_fraction`` which clusters fit a model;
    ``oversize_fallback`` (x diameter) the largest cluster tried when none fits;
    ``n_starts`` random start rotations; ``center_offset`` (x diameter) how far behind the
    visible centroid the object's centre starts; ``coarse_points``, ``coarse_iterations``,
    ``refine_top``, ``fine_points``, ``fine_iterations`` the two ICP stages;
    ``inlier_threshold_m`` the scoring distance; ``model_points`` model samples;
    ``use_masks`` cluster only the instance mask's pixels when masks are given.
    """

    name: ClassVar[str] = "dbscan-icp"
    defaults: ClassVar[dict[str, Any]] = {
        **SCENE_DEFAULTS,
        "n_starts": 24,
        "center_offset": 0.25,
        "coarse_points": 150,
        "coarse_iterations": 10,
        "refine_top": 2,
        "fine_points": 800,
        "fine_iterations": 15,
        "inlier_threshold_m": 0.01,
        "model_points": 1000,
        "use_masks": False,
    }

    def setup(self, objects: Mapping[int, ObjectModel]) -> None:
        self.models = model_clouds(objects, self.options["model_points"], seed=self.seed)
        self.scene = SceneOptions.from_options(self.options)
        self._plane_extent = self.scene.min_table_extent_m(
            m.diameter_m for m in self.models.values()
        )

    def estimate(
        self,
        frame: Frame,
        rgb: np.ndarray | None,
        depth_m: np.ndarray,
        obj_ids: Sequence[int],
        masks: Mapping[int, np.ndarray] | None = None,
    ) -> list[Estimate]:
        opts = self.options
        rng = self.frame_rng(frame)
        starts = random_rotations(opts["n_starts"], rng)
        starts[0] = np.eye(3)
        K = np.asarray(frame.K, dtype=np.float64)
        obj_ids = [int(o) for o in dict.fromkeys(obj_ids)]
        per_object_clusters: dict[int, list] = {}
        if opts["use_masks"] and masks:
            for o in obj_ids:
                if o in masks:
                    per_object_clusters[o] = scene_clusters(
                        depth_m, K, self.scene, rng, masks[o], self._plane_extent
                    )
        shared = None
        # candidates: (score, obj_id, cluster key, R, t)
        cands: list[tuple[float, int, tuple, np.ndarray, np.ndarray]] = []
        for o in obj_ids:
            model = self.models.get(o)
            if model is None:
                continue
            if o in per_object_clusters:
                clusters, tag = per_object_clusters[o], ("mask", o)
            else:
                if shared is None:
                    shared = scene_clusters(
                        depth_m, K, self.scene, rng, None, self._plane_extent
                    )
                clusters, tag = shared, ("scene",)
            for ci in candidate_clusters(clusters, model.diameter_m, self.scene):
                cluster, raw = clusters[ci]
                R, t, score = register_cluster(cluster, raw, model, depth_m, K, starts, opts, rng)
                cands.append((score, o, tag + (ci,), R, t))
        chosen = assign(cands)
        # the 2D stage: the pixels of the cluster each chosen pose was fitted to
        clusters_of = {("scene",): shared or [], **{("mask", o): c
                                                     for o, c in per_object_clusters.items()}}
        segs = []
        for o, (s, R, _) in sorted(chosen.items()):
            tag = next(c[2] for c in cands if c[1] == o and c[3] is R)
            raw = clusters_of[tag[:-1]][tag[-1]][1]
            segs.append(Segment(o, float(s), mask_of_points(raw, K, depth_m.shape)))
        self._segments = segs
        return [
            Estimate(frame.scene_id, frame.im_id, o, float(s), R, t)
            for o, (s, R, t) in sorted(chosen.items())
        ]
