"""Shared pieces of the classical baselines: point clouds from depth, table-plane removal,
Euclidean clustering, normals, pose scoring, and model clouds.

Kabsch and point-to-plane ICP live in :mod:`u6d_bench.geometry.registration` (they need
nothing of the baselines), PROSAC in :mod:`u6d_bench.baselines.prosac`; they are
re-exported here under their old import path.

Plain functions over numpy arrays, metres, poses model -> camera (``x_cam = R x + t``).
Every random choice takes a ``seed`` (or a Generator) so that a baseline is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from u6d_bench.baselines.prosac import ProsacResult, prosac  # noqa: F401 (re-exported)
from u6d_bench.errors import U6DError
from u6d_bench.geometry.registration import icp_point_to_plane, kabsch  # noqa: F401 (re-exported)

#: Scene preparation options shared by the classical baselines (back-projection, table
#: plane removal, clustering, cluster-size gate): one place, so the methods agree.
SCENE_DEFAULTS: dict = {
    "voxel_m": 0.005,
    "max_depth_m": 2.0,
    "remove_plane": True,
    "plane_threshold_m": 0.01,
    "plane_min_fraction": 0.15,
    "plane_iterations": 200,
    "plane_min_extent": 1.5,
    "plane_min_image_fraction": 0.5,
    "cluster_eps_m": 0.012,
    "cluster_min_samples": 4,
    "min_cluster_points": 30,
    "extent_tolerance": 0.2,
    "min_extent_fraction": 0.2,
}

# ----------------------------------------------------------------------------- clouds


def backproject(
    depth_m: np.ndarray,
    K: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    max_depth_m: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Lift a depth image to camera-frame points.

    Parameters
    ----------
    depth_m : (H, W) float
        Depth along the optical axis, metres; 0 (or non-finite) = missing.
    K : (3, 3) float
        Intrinsics, pixels.
    mask : (H, W) bool, optional
        Only these pixels.
    max_depth_m : float
        Pixels farther than this are dropped.

    Returns
    -------
    points : (N, 3) float64, metres
    pixels : (N, 2) int64, (u, v) = (column, row) of each point
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise U6DError(f"depth must be an (H, W) image, got shape {depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0) & (depth <= max_depth_m)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(valid)
    z = depth[v, u]
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1), np.stack([u, v], axis=1).astype(np.int64)


def voxel_downsample(points: np.ndarray, voxel_m: float, *, return_inverse: bool = False):
    """Centroid of the points in each occupied voxel (deterministic order: voxel index).

    Parameters
    ----------
    points : (N, 3) float, metres
    voxel_m : float
        Edge of the voxel grid, metres; <= 0 returns the points unchanged.
    return_inverse : bool
        Also return, for every input point, the index of its voxel.

    Returns
    -------
    (M, 3) float64, M <= N ; and (N,) int64 if ``return_inverse``
    """
    p = np.asarray(points, dtype=np.float64)
    if voxel_m <= 0 or len(p) == 0:
        return (p.copy(), np.arange(len(p))) if return_inverse else p.copy()
    keys = np.floor(p / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if np.prod(span.astype(np.float64)) < 2**62:
        # one int64 per voxel (row-major over the grid): same order as unique rows, faster
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, p)
    out = sums / counts[:, None]
    return (out, inverse) if return_inverse else out


def estimate_normals(
    points: np.ndarray, k: int = 16, *, viewpoint: np.ndarray | None = None
) -> np.ndarray:
    """Unit normals by PCA of each point's ``k`` nearest neighbours.

    Parameters
    ----------
    points : (N, 3) float
    k : int
        Neighbourhood size (including the point).
    viewpoint : (3,) float, optional
        Normals are flipped to face it (e.g. the camera centre). Without it they face
        away from the points' centroid (right for convex shapes only).

    Returns
    -------
    (N, 3) float64
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if n < 3:
        return np.tile([0.0, 0.0, 1.0], (n, 1))
    k = int(min(max(k, 3), n))
    _, idx = cKDTree(p).query(p, k=k)
    nb = p[idx] - p[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    ref = np.asarray(viewpoint, dtype=np.float64) - p if viewpoint is not None else p - p.mean(0)
    flip = np.einsum("ni,ni->n", normals, ref) < 0
    normals[flip] *= -1
    return normals


# ----------------------------------------------------------------------------- plane


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . x + offset = 0`` (unit normal, metres) and its inliers."""

    normal: np.ndarray  # (3,)
    offset: float
    inliers: np.ndarray  # (N,) bool

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset


def fit_plane_ransac(
    points: np.ndarray,
    threshold_m: float,
    *,
    iterations: int = 200,
    seed: int | np.random.Generator = 0,
    max_eval_points: int = 20000,
) -> Plane | None:
    """The dominant plane of a cloud by RANSAC, refined by least squares on its inliers.

    Parameters
    ----------
    points : (N, 3) float, metres
    threshold_m : float
        Inlier distance to the plane.
    iterations : int
        Number of random 3-point hypotheses (all scored at once).
    seed : int or Generator
    max_eval_points : int
        Hypotheses are scored on a fixed random subset of at most this many points.

    Returns
    -------
    Plane or None
        None if the cloud has fewer than 3 points.
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return None
    rng = np.random.default_rng(seed)
    sub = p if len(p) <= max_eval_points else p[rng.choice(len(p), max_eval_points, False)]
    tri = sub[rng.integers(0, len(sub), size=(iterations, 3))]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(nrm, axis=1)
    ok = length > 1e-12
    if not ok.any():
        return None
    nrm = nrm[ok] / length[ok, None]
    off = -np.einsum("hi,hi->h", nrm, tri[ok, 0])
    counts = (np.abs(sub @ nrm.T + off) < threshold_m).sum(axis=0)
    best = int(np.argmax(counts))
    normal, offset = nrm[best], off[best]
    for _ in range(2):  # least-squares refit on the inliers, twice
        inl = np.abs(p @ normal + offset) < threshold_m
        if inl.sum() < 3:
            break
        c = p[inl].mean(axis=0)
        normal = np.linalg.svd(p[inl] - c, full_matrices=False)[2][2]
        offset = -float(normal @ c)
    inliers = np.abs(p @ normal + offset) < threshold_m
    return Plane(normal=normal, offset=float(offset), inliers=inliers)


def remove_plane(
    points: np.ndarray,
    threshold_m: float,
    *,
    viewpoint: np.ndarray | None = None,
    min_inlier_fraction: float = 0.15,
    min_extent_m: float = 0.0,
    max_behind_fraction: float = 0.05,
    K: np.ndarray | None = None,
    image_size: tuple[int, int] | None = None,
    min_image_fraction: float = 0.0,
    iterations: int = 200,
    seed: int | np.random.Generator = 0,
) -> np.ndarray:
    """Mask of the points that are not the supporting (table) plane nor beyond it.

    The plane is found by :func:`fit_plane_ransac`; it counts as a table only if at least
    ``min_inlier_fraction`` of the points lie on it and its inliers span more than
    ``min_extent_m`` (box diagonal), so that an object's flat face is never taken for
    the table, and at most ``max_behind_fraction`` of the points lie beyond it (seen from
    ``viewpoint``, nothing stands behind a table; a plane cut through objects has points
    on both sides). Isolated objects thus keep every point. Points on the far side of
    the plane from ``viewpoint`` (default: the camera centre, under the table) go with it.
    With ``K`` and ``image_size`` (width, height), the inliers must also span at least
    ``min_image_fraction`` of the image diagonal in pixels: a table reaches the image's
    edges, a few objects side by side at one depth (which a plane also fits) do not.

    Returns
    -------
    (N,) bool, True = keep
    """
    p = np.asarray(points, dtype=np.float64)
    keep = np.ones(len(p), dtype=bool)
    plane = fit_plane_ransac(p, threshold_m, iterations=iterations, seed=seed)
    if plane is None or plane.inliers.mean() < min_inlier_fraction:
        return keep
    on = p[plane.inliers]
    if np.linalg.norm(on.max(axis=0) - on.min(axis=0)) <= min_extent_m:
        return keep
    if K is not None and image_size is not None and min_image_fraction > 0:
        K = np.asarray(K, dtype=np.float64)
        z = np.maximum(on[:, 2], 1e-9)
        uv = np.stack([K[0, 0] * on[:, 0] / z + K[0, 2], K[1, 1] * on[:, 1] / z + K[1, 2]], 1)
        span = np.linalg.norm(uv.max(axis=0) - uv.min(axis=0))
        if span < min_image_fraction * float(np.hypot(*image_size)):
            return keep
    eye = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
    side = np.sign(plane.normal @ eye + plane.offset) or 1.0
    height = plane.signed_distance(p) * side
    if np.mean(height < -threshold_m) > max_behind_fraction:
        return keep
    return height > threshold_m


# ----------------------------------------------------------------------------- clustering


def euclidean_clusters(points: np.ndarray, eps_m: float, min_samples: int = 1) -> np.ndarray:
    """DBSCAN clustering by connected components of a KD-tree radius graph.

    Core points have at least ``min_samples`` points (themselves included) within
    ``eps_m``; clusters are the connected components of core points linked within
    ``eps_m``; a non-core point within ``eps_m`` of a core point joins the cluster of its
    nearest such core point (DBSCAN assigns borders to any; nearest keeps it
    deterministic); the rest is noise.

    Parameters
    ----------
    points : (N, 3) float, metres
    eps_m : float
    min_samples : int

    Returns
    -------
    (N,) int64
        Cluster label, 0 = largest cluster, 1 = next, ...; -1 = noise.
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    tree = cKDTree(p)
    pairs = tree.query_pairs(eps_m, output_type="ndarray")
    degree = np.bincount(pairs.reshape(-1), minlength=n) + 1
    core = degree >= min_samples
    both = core[pairs[:, 0]] & core[pairs[:, 1]]
    cp = pairs[both]
    graph = coo_matrix((np.ones(len(cp)), (cp[:, 0], cp[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    labels[core] = comp[core]
    border = ~core
    if border.any() and core.any():
        d, j = cKDTree(p[core]).query(p[border], distance_upper_bound=eps_m)
        hit = np.isfinite(d)
        idx = np.nonzero(border)[0]
        labels[idx[hit]] = labels[np.nonzero(core)[0][j[hit]]]
    # relabel 0..C-1 by decreasing size, ties by smallest member index
    valid = labels >= 0
    if not valid.any():
        return labels
    uniq, first, counts = np.unique(labels[valid], return_index=True, return_counts=True)
    order = np.lexsort((first, -counts))
    remap = np.empty(uniq.max() + 1, dtype=np.int64)
    remap[uniq[order]] = np.arange(len(uniq))
    labels[valid] = remap[labels[valid]]
    return labels


# ----------------------------------------------------------------------------- models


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


def visible_inlier_ratio(
    model: ModelCloud,
    R: np.ndarray,
    t: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    threshold_m: float,
    *,
    min_visible: int = 10,
) -> np.ndarray:
    """Fraction of the model's visible surface that the depth image confirms, per pose.

    Model points facing the camera and projecting inside the image onto a valid depth
    pixel are compared with it: within ``threshold_m`` = inlier, farther than the model
    (the camera sees through where the object should be) = outlier, nearer = occluded and
    not counted. Ratio = inliers / (inliers + outliers), each inlier weighted by
    :func:`inlier_weight` so that a tighter fit scores higher; 0 when fewer than
    ``min_visible`` points are decided.

    Returns
    -------
    (S,) float in [0, 1]
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(-1, 3)
    depth = np.asarray(depth_m, dtype=np.float64)
    H, W = depth.shape
    K = np.asarray(K, dtype=np.float64)
    x = np.einsum("sij,nj->sni", R, model.points) + t[:, None, :]
    nrm = np.einsum("sij,nj->sni", R, model.normals)
    z = x[..., 2]
    facing = (np.einsum("sni,sni->sn", nrm, -x) > 0) & (z > 1e-6)
    zs = np.where(z > 1e-6, z, 1.0)
    u = np.round(K[0, 0] * x[..., 0] / zs + K[0, 2]).astype(np.int64)
    v = np.round(K[1, 1] * x[..., 1] / zs + K[1, 2]).astype(np.int64)
    inside = facing & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    obs = np.where(inside, depth[np.clip(v, 0, H - 1), np.clip(u, 0, W - 1)], 0.0)
    seen = inside & (obs > 0)
    gap = obs - z
    inl = seen & (np.abs(gap) < threshold_m)
    out = seen & (gap >= threshold_m)
    decided = inl.sum(axis=1) + out.sum(axis=1)
    soft = np.where(inl, inlier_weight(gap, threshold_m), 0.0).sum(axis=1)
    return np.where(decided >= min_visible, soft / np.maximum(decided, 1), 0.0)


def scene_fitness(
    scene: np.ndarray, model: ModelCloud, R: np.ndarray, t: np.ndarray, threshold_m: float
) -> np.ndarray:
    """Fraction of scene points within ``threshold_m`` of the posed model, per pose (S,).

    Each point counts :func:`inlier_weight` of its distance (1 on the surface).
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(scene, dtype=np.float64)
    x = np.einsum("sji,snj->sni", R, q[None] - t[:, None, :])
    d, _ = model.tree.query(x.reshape(-1, 3), distance_upper_bound=threshold_m)
    return inlier_weight(d, threshold_m).reshape(len(R), len(q)).mean(axis=1)


def inlier_weight(distance: np.ndarray, threshold_m: float) -> np.ndarray:
    """Soft inlier count: ``1 - (d / threshold)^2`` inside the threshold, 0 outside."""
    r = np.abs(np.asarray(distance, dtype=np.float64)) / threshold_m
    return np.where(r < 1, 1 - r * r, 0.0)


# ----------------------------------------------------------------------------- models


def model_cloud(obj, n_points: int = 1000, *, seed: int = 0, use_mesh: bool = True) -> ModelCloud:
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
