"""Pose estimators: the plugin interface, its registry, and the classical baselines.

- :class:`Estimator` (``base``): the interface every method implements.
- :func:`list_estimators`, :func:`load_estimator` (``registry``): methods found through
  the entry-point group ``u6d_bench.estimators``.
- ``common``: depth -> points, table-plane RANSAC, DBSCAN clustering, point-to-plane ICP,
  pose scoring and :func:`prosac` (shared by every baseline).
- ``runner``: what ``u6d-predict`` runs (resumable result files, workers, Dask).
- Built-in methods: ``dbscan_icp`` (``dbscan-icp``), ``fpfh_ransac`` (``fpfh-ransac``),
  ``cor3d`` (``3dcor``, the network baseline).
"""

from u6d_bench.baselines.base import Estimator, frame_seed
from u6d_bench.baselines.prosac import ProsacResult, prosac
from u6d_bench.baselines.registry import EstimatorInfo, list_estimators, load_estimator

__all__ = [
    "Estimator",
    "EstimatorInfo",
    "ProsacResult",
    "frame_seed",
    "list_estimators",
    "load_estimator",
    "prosac",
]
