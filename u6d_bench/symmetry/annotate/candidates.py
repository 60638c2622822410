"""Candidate symmetry axes from several independent sources.

Each source is cheap and misses some shapes; together they contain every axis of the
common symmetry groups (up to noise, which refinement removes):

- second-moment (covariance) eigenvectors: the axes of a non-isotropic shape;
- peaks of the surface-normal distribution: large flat faces (prism sides, polyhedron
  faces, box faces);
- directions to the extreme points: vertices of polyhedra and pyramids;
- extrema of the third and fourth directional moments: the axes of shapes whose inertia
  is isotropic (tetrahedron, cube, icosahedron), where the eigenvectors are arbitrary;
- colour-weighted centroid and principal axes (appearance mode): where a label sits;
- pairwise sums, differences and cross products of the above (edge midpoints, axes
  between two faces, perpendiculars).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors, (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = np.pi * (3 - np.sqrt(5)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def canonical(axes: np.ndarray) -> np.ndarray:
    """Unit axes with their largest component positive (an axis line has no sign)."""
    a = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    n = np.linalg.norm(a, axis=1)
    a = a[n > 1e-9] / n[n > 1e-9, None]
    s = np.sign(a[np.arange(len(a)), np.argmax(np.abs(a), axis=1)])
    return a * s[:, None]


def dedupe_axes(axes: np.ndarray, tol_deg: float = 2.0) -> np.ndarray:
    """Drop axes within ``tol_deg`` of an earlier one (sign ignored); keeps order."""
    a = canonical(axes)
    if len(a) == 0:
        return a
    cos = np.abs(a @ a.T)
    dup = np.triu(cos > np.cos(np.radians(tol_deg)), k=1).any(axis=0)
    return a[~dup]


def _peaks(dirs: np.ndarray, values: np.ndarray, k: int, top: int, largest=True) -> np.ndarray:
    """Local extrema of a function sampled on unit directions (k nearest neighbours)."""
    tree = cKDTree(dirs)
    _, nb = tree.query(dirs, k=k + 1)
    nb = np.asarray(nb)  # (n, k + 1) indices; the stubs also allow a scalar
    v = values if largest else -values
    is_peak = (v[:, None] >= v[nb[:, 1:]]).all(axis=1)
    idx = np.flatnonzero(is_peak)
    return dirs[idx[np.argsort(-v[idx])][:top]]


def eigen_axes(points: np.ndarray, centroid: np.ndarray, weights=None):
    """Eigenvalues (descending) and eigenvectors (columns) of the point covariance."""
    X = points - centroid
    w = np.ones(len(X)) if weights is None else weights
    C = (X * w[:, None]).T @ X / w.sum()
    val, vec = np.linalg.eigh(C)
    return val[::-1], vec[:, ::-1]


def normal_peaks(normals: np.ndarray, top: int = 12, n_dirs: int = 1500) -> np.ndarray:
    """Directions where many surface normals point (large flat faces), mean-refined."""
    dirs = fibonacci_sphere(n_dirs)
    tree = cKDTree(dirs)
    _, lab = tree.query(normals)
    hist = np.bincount(lab, minlength=n_dirs).astype(float)
    # Smooth over neighbours so a face straddling two bins still peaks.
    _, nb = tree.query(dirs, k=7)
    smooth = hist[nb].sum(axis=1)
    peaks = _peaks(dirs, smooth, 6, top)
    out = []
    for p in peaks:
        near = normals[normals @ p > np.cos(np.radians(8))]
        m = near.mean(axis=0) if len(near) else p
        out.append(m / np.linalg.norm(m))
    return np.array(out).reshape(-1, 3)


def extreme_directions(points: np.ndarray, centroid: np.ndarray, top: int = 12) -> np.ndarray:
    """Directions from the centroid to locally farthest points (polyhedron vertices)."""
    X = points - centroid
    r = np.linalg.norm(X, axis=1)
    order = np.argsort(-r)[: max(50, len(X) // 20)]
    D = X[order] / r[order, None]
    out = []
    taken = np.zeros(len(D), bool)
    for i in range(len(D)):
        if taken[i]:
            continue
        close = D @ D[i] > np.cos(np.radians(12))
        taken |= close
        out.append(D[i])
        if len(out) >= top:
            break
    return np.array(out).reshape(-1, 3)


def moment_extrema(points: np.ndarray, centroid: np.ndarray, top: int = 6) -> np.ndarray:
    """Extrema over directions u of mean((u.x)^3) and mean((u.x)^4)."""
    X = points - centroid
    X = X[:: max(1, len(X) // 1000)]
    dirs = fibonacci_sphere(800)
    proj = X @ dirs.T
    sq = proj * proj
    out = []
    for f in ((sq * proj).mean(axis=0), (sq * sq).mean(axis=0)):
        out.append(_peaks(dirs, f, 8, top, largest=True))
        out.append(_peaks(dirs, f, 8, top, largest=False))
    return np.concatenate(out)


def colour_axes(points, centroid, colours) -> np.ndarray:
    """Where colour deviates from the typical colour: its centroid direction and axes."""
    dev = np.linalg.norm(colours - np.median(colours, axis=0), axis=1)
    if dev.sum() <= 1e-9:
        return np.zeros((0, 3))
    cw = (points * dev[:, None]).sum(axis=0) / dev.sum()
    _, vec = eigen_axes(points, cw, dev)
    return np.concatenate([(cw - centroid)[None], vec.T])


def combine(axes: np.ndarray, limit: int = 14) -> np.ndarray:
    """Pairwise normalised sums, differences and cross products of the first ``limit``."""
    a = canonical(axes)[:limit]
    i, j = np.triu_indices(len(a), k=1)
    return np.concatenate([a[i] + a[j], a[i] - a[j], np.cross(a[i], a[j])])
