"""Object models as the classical baselines use them: surface samples with unit normals
and a KD-tree (:class:`ModelCloud`), built once per object in an estimator's ``setup``.

Model frame, metres. A :class:`ModelCloud` is a
:class:`~u6d_bench.geometry.registration.OrientedCloud`, what ICP and the scene scores
match against.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from u6d_bench.baselines.scene import estimate_normals
from u6d_bench.errors import U6DError
from u6d_bench.records import ObjectModel


@dataclass(frozen=True, eq=False)
class ModelCloud:
    """An object's model as ICP and scoring use it: points, unit normals, a KD-tree.

    Build with :meth:`from_points`; model frame, metres.
    """

    points: np.ndarray  # (M, 3)
    normals: np.ndarray  # (M, 3), outward
    tree: cKDTree
    diameter_m: float
    center: np.ndarray  # (3,) centre of the bounding box

    @classmethod
    def from_points(
        cls, points: np.ndarray, normals: np.ndarray | None = None, diameter_m: float | None = None
    ) -> ModelCloud:
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 4:
            raise U6DError(f"a model needs (M >= 4, 3) points, got shape {p.shape}")
        n = estimate_normals(p) if normals is None else np.asarray(normals, dtype=np.float64)
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        center = 0.5 * (p.min(axis=0) + p.max(axis=0))
        if diameter_m is None or not np.isfinite(diameter_m):
            diameter_m = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
        return cls(
            points=p, normals=n, tree=cKDTree(p), diameter_m=float(diameter_m), center=center
        )


def model_cloud(
    obj: ObjectModel, n_points: int = 1000, *, seed: int = 0, use_mesh: bool = True
) -> ModelCloud:
    """The :class:`ModelCloud` of an :class:`~u6d_bench.records.ObjectModel`.

    With a loadable mesh: ``n_points`` area-uniform surface samples with their faces'
    normals; otherwise the evaluation points (every ``k``-th to keep ``n_points``) with
    PCA normals facing away from the centroid.

    Raises
    ------
    U6DError
        Neither a mesh nor evaluation points.
    """
    if use_mesh and obj.mesh_path is not None:
        try:
            import trimesh

            mesh = obj.load_mesh()
            pts, face = trimesh.sample.sample_surface(mesh, int(n_points), seed=int(seed))
            return ModelCloud.from_points(
                np.asarray(pts), np.asarray(mesh.face_normals)[face], obj.diameter_m
            )
        except (U6DError, OSError, ValueError):
            pass  # a missing/unreadable mesh: fall back to the evaluation points
    if obj.points is None or len(obj.points) < 4:
        raise U6DError(
            "object has neither a readable mesh nor evaluation points",
            obj=obj.obj_id,
            hint="give the dataset root (--data) so the meshes can be read, or a bundle",
        )
    p = np.asarray(obj.points, dtype=np.float64)
    if len(p) > n_points:
        p = p[np.linspace(0, len(p) - 1, int(n_points)).astype(np.int64)]
    return ModelCloud.from_points(p, None, obj.diameter_m)


def model_clouds(
    objects: Mapping[int, ObjectModel], n_points: int, *, seed: int = 0
) -> dict[int, ModelCloud]:
    """:func:`model_cloud` of every object, by integer object id (built in id order).

    What each baseline's ``setup`` builds first; the same ``seed`` for every object, so
    that an object's cloud does not depend on which others are in the benchmark.
    """
    return {
        int(k): model_cloud(obj, n_points, seed=seed) for k, obj in sorted(objects.items())
    }
