"""Scene preparation for the classical baselines: depth -> points, voxel thinning, normals,
the table plane, Euclidean clusters, the clusters that fit an object, and the scores of a
posed model against the scene.

Plain functions over numpy arrays, metres, poses model -> camera (``x_cam = R x + t``).
Every random choice takes a ``seed`` (or a Generator) so that a baseline is deterministic.
The options these steps share are one :class:`SceneOptions`, so the methods agree.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from u6d_bench.errors import U6DError
from u6d_bench.geometry.registration import OrientedCloud

# ----------------------------------------------------------------------------- options


@dataclass(frozen=True)
class SceneOptions:
    """Scene preparation options shared by ``dbscan-icp`` and ``fpfh-ransac``: back-projection,
    table-plane removal, clustering and which clusters fit an object.

    Each is also an estimator option of the same name (``-O voxel_m=0.004``); an estimator
    reads them with :meth:`from_options`. ``docs/baselines.md`` says where each value comes
    from.

    Attributes
    ----------
    voxel_m : float
        Edge of the voxel grid the cloud is thinned on, metres.
    max_depth_m : float
        Pixels farther than this are dropped, metres.
    remove_plane : bool
        Look for a table plane and drop it and everything beyond it.
    plane_threshold_m : float
        Inlier distance to the plane, metres.
    plane_min_fraction : float
        Fraction of the points a plane must hold to be the table.
    plane_iterations : int
        RANSAC hypotheses.
    plane_min_extent : float
        A table spans more than this many times the largest model diameter.
    plane_min_image_fraction : float
        ... and at least this fraction of the image diagonal, in pixels.
    cluster_eps_m : float
        DBSCAN radius, metres.
    cluster_min_samples : int
        DBSCAN core-point neighbourhood size (the point included).
    min_cluster_points : int
        Smaller clusters are dropped.
    extent_tolerance, min_extent_fraction : float
        A cluster fits an object of diameter d when its extent lies in
        [``min_extent_fraction`` d, (1 + ``extent_tolerance``) d + 2 voxels].
    oversize_fallback : float
        When no cluster fits, those up to this many diameters are tried (touching objects
        merge into one cluster); 0 = none.
    """

    voxel_m: float = 0.005
    max_depth_m: float = 2.0
    remove_plane: bool = True
    plane_threshold_m: float = 0.01
    plane_min_fraction: float = 0.15
    plane_iterations: int = 200
    plane_min_extent: float = 1.5
    plane_min_image_fraction: float = 0.5
    cluster_eps_m: float = 0.012
    cluster_min_samples: int = 4
    min_cluster_points: int = 30
    extent_tolerance: float = 0.2
    min_extent_fraction: float = 0.2
    oversize_fallback: float = 2.5

    @classmethod
    def from_options(cls, options: Mapping[str, Any]) -> SceneOptions:
        """The scene options among an estimator's options (others are ignored, missing ones
        take their defaults)."""
        return cls(**{f.name: options[f.name] for f in fields(cls) if f.name in options})

    def min_table_extent_m(self, diameters_m: Iterable[float]) -> float:
        """How wide a plane must be to be the table: ``plane_min_extent`` x the largest
        object diameter (a plane no wider is an object's face)."""
        return self.plane_min_extent * max(diameters_m, default=0.0)


#: The defaults of :class:`SceneOptions` as estimator options (``Estimator.defaults``).
SCENE_DEFAULTS: dict = asdict(SceneOptions())


def _scene_options(opts: SceneOptions | Mapping[str, Any], **missing: Any) -> SceneOptions:
    """``opts`` as :class:`SceneOptions` (a mapping of estimator options is converted;
    ``missing`` gives defaults that differ from the dataclass's)."""
    if isinstance(opts, SceneOptions):
        return opts
    return SceneOptions.from_options({**missing, **opts})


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
    # per-voxel sums in input order, as np.add.at adds them (the same bits), ~25x faster
    n = len(counts)
    sums = np.stack([np.bincount(inverse, p[:, a], n) for a in range(3)], axis=1)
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


def scene_clusters(
    depth_m: np.ndarray,
    K: np.ndarray,
    opts: SceneOptions | Mapping[str, Any],
    rng: np.random.Generator,
    mask: np.ndarray | None = None,
    min_plane_extent_m: float = 0.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Depth -> thinned cloud -> table removed -> clusters, biggest first.

    Parameters
    ----------
    depth_m : (H, W) float
        Depth image, metres (0 = missing).
    K : (3, 3) float
        Intrinsics, pixels.
    opts : SceneOptions or mapping
        The scene options (a mapping of estimator options is read with
        :meth:`SceneOptions.from_options`).
    rng : Generator
        The table RANSAC's randomness.
    mask : (H, W) bool, optional
        Only these pixels.
    min_plane_extent_m : float
        A plane no wider (box diagonal of its inliers, metres) is not the table
        (:meth:`SceneOptions.min_table_extent_m`).

    Returns
    -------
    list of (voxel centroids (n_i, 3), raw points (r_i, 3)) per cluster, metres.
    """
    o = _scene_options(opts)
    raw, _ = backproject(depth_m, K, mask=mask, max_depth_m=o.max_depth_m)
    pts, voxel_of = voxel_downsample(raw, o.voxel_m, return_inverse=True)
    keep = np.ones(len(pts), dtype=bool)
    if o.remove_plane and len(pts) >= 3:
        keep = remove_plane(
            pts,
            o.plane_threshold_m,
            min_inlier_fraction=o.plane_min_fraction,
            min_extent_m=min_plane_extent_m,
            K=K,
            image_size=(depth_m.shape[1], depth_m.shape[0]),
            min_image_fraction=o.plane_min_image_fraction,
            iterations=o.plane_iterations,
            seed=rng,
        )
    labels = np.full(len(pts), -1, dtype=np.int64)
    labels[keep] = euclidean_clusters(pts[keep], o.cluster_eps_m, o.cluster_min_samples)
    raw_labels = labels[voxel_of]
    out = []
    for c in range(int(labels.max()) + 1 if len(labels) else 0):
        members = pts[labels == c]
        if len(members) < o.min_cluster_points:
            break  # labels are sorted by size
        out.append((members, raw[raw_labels == c]))
    return out


def cluster_extent(points: np.ndarray) -> float:
    """Diagonal of the cluster's box in its principal axes, metres."""
    c = points - points.mean(axis=0)
    axes = np.linalg.svd(c, full_matrices=False)[2]
    local = c @ axes.T
    return float(np.linalg.norm(local.max(axis=0) - local.min(axis=0)))


def candidate_clusters(
    clusters, diameter_m: float, opts: SceneOptions | Mapping[str, Any]
) -> list[int]:
    """Indices of the clusters whose extent fits an object of ``diameter_m``.

    Fits: ``min_extent_fraction`` x diameter <= extent <= (1 + ``extent_tolerance``) x
    diameter + 2 voxels. When none fits and ``oversize_fallback`` > 0, the clusters up to
    that many diameters (touching objects merge into one cluster).

    ``clusters`` as :func:`scene_clusters` returns them; ``opts`` the scene options (a
    mapping without ``oversize_fallback`` means no fallback, as it always has).
    """
    o = _scene_options(opts, oversize_fallback=0.0)
    hi = diameter_m * (1 + o.extent_tolerance) + 2 * o.voxel_m
    lo = diameter_m * o.min_extent_fraction
    ext = [cluster_extent(c) for c, _ in clusters]
    fits = [ci for ci, e in enumerate(ext) if lo <= e <= hi]
    if not fits and o.oversize_fallback > 0:
        big = o.oversize_fallback * diameter_m
        fits = [ci for ci, e in enumerate(ext) if hi < e <= big]
    return fits


# ----------------------------------------------------------------------------- scoring


def visible_inlier_ratio(
    model: OrientedCloud,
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
    scene: np.ndarray, model: OrientedCloud, R: np.ndarray, t: np.ndarray, threshold_m: float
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
