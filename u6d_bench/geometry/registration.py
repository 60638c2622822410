"""Rigid registration of point sets: Kabsch (least squares from matches) and
point-to-plane ICP (from nearest neighbours on an oriented model), both batched.

Plain functions over numpy arrays, metres, poses model -> camera (``x_cam = R x + t``), as
``trimesh.registration`` has them for meshes. ICP matches against any
:class:`OrientedCloud`: points, unit normals and a KD-tree over the points (the baselines'
``ModelCloud`` is one).
"""

from __future__ import annotations

from typing import Protocol, cast

import numpy as np
from scipy.spatial import cKDTree


class OrientedCloud(Protocol):
    """What ICP needs of a model: (M, 3) points, their (M, 3) unit normals (outward) and a
    KD-tree over the points (``scipy.spatial.cKDTree``), model frame, metres."""

    @property
    def points(self) -> np.ndarray: ...

    @property
    def normals(self) -> np.ndarray: ...

    @property
    def tree(self) -> cKDTree: ...


def kabsch(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform with ``dst ≈ R src + t`` (batched, no reflection).

    Parameters
    ----------
    src, dst : (..., N, 3) float
    weights : (..., N) float, optional

    Returns
    -------
    R : (..., 3, 3) float64
    t : (..., 3) float64
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    w = np.ones(src.shape[:-1]) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / np.maximum(w.sum(axis=-1, keepdims=True), 1e-300)
    cs = np.einsum("...n,...ni->...i", w, src)
    cd = np.einsum("...n,...ni->...i", w, dst)
    H = np.einsum("...n,...ni,...nj->...ij", w, src - cs[..., None, :], dst - cd[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.matmul(np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2))))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
    t = cd - np.einsum("...ij,...j->...i", R, cs)
    return R, t


def _small_rotation(omega: np.ndarray) -> np.ndarray:
    """Rotation matrices exp([omega]x) for (..., 3) rotation vectors."""
    theta = np.linalg.norm(omega, axis=-1)
    safe = np.where(theta > 1e-12, theta, 1.0)
    k = omega / safe[..., None]
    Kx = np.zeros(omega.shape[:-1] + (3, 3))
    Kx[..., 0, 1], Kx[..., 0, 2] = -k[..., 2], k[..., 1]
    Kx[..., 1, 0], Kx[..., 1, 2] = k[..., 2], -k[..., 0]
    Kx[..., 2, 0], Kx[..., 2, 1] = -k[..., 1], k[..., 0]
    s = np.sin(theta)[..., None, None]
    c = (1 - np.cos(theta))[..., None, None]
    R = np.eye(3) + s * Kx + c * (Kx @ Kx)
    return np.where((theta > 1e-12)[..., None, None], R, np.eye(3))


def icp_point_to_plane(
    scene: np.ndarray,
    model: OrientedCloud,
    R0: np.ndarray,
    t0: np.ndarray,
    *,
    iterations: int = 30,
    max_corr_m: float | tuple[float, float] = 0.02,
    tol: float = 1e-7,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point-to-plane ICP of scene points onto a model, from several starts at once.

    Each scene point (the visible surface) is matched to its nearest model point; the
    update minimises the squared distances to the model's tangent planes (linearised,
    Gauss-Newton), over pairs closer than ``max_corr_m``.

    Parameters
    ----------
    scene : (N, 3) float
        Camera-frame points, metres.
    model : OrientedCloud
        Model-frame points, unit normals and their KD-tree.
    R0, t0 : (S, 3, 3), (S, 3) float
        Start poses (model -> camera).
    iterations : int
    max_corr_m : float or (start, end)
        Correspondence cut-off; a pair shrinks geometrically from start to end.
    tol : float
        Stop a start when its update (rad + m) is smaller.

    Returns
    -------
    R : (S, 3, 3), t : (S, 3)
        Refined poses, model -> camera.
    rmse : (S,) float
        Point-to-plane RMS residual of the final inlier pairs, metres (inf if none).
    """
    q = np.asarray(scene, dtype=np.float64)
    R = np.array(R0, dtype=np.float64).reshape(-1, 3, 3)
    t = np.array(t0, dtype=np.float64).reshape(-1, 3)
    S, N = len(R), len(q)
    rmse = np.full(S, np.inf)
    if N < 6:
        return R, t, rmse
    if np.isscalar(max_corr_m):
        cuts = np.full(iterations, float(cast(float, max_corr_m)))
    else:
        a, b = cast("tuple[float, float]", max_corr_m)
        cuts = np.geomspace(a, b, max(iterations, 1))
    active = np.ones(S, dtype=bool)
    for it in range(iterations):
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            break
        # scene points in the model frame: x = R^T (q - t)
        x = np.einsum("sji,snj->sni", R[idx], q[None] - t[idx, None, :])
        d, j = model.tree.query(x.reshape(-1, 3))
        d, j = np.asarray(d).reshape(len(idx), N), np.asarray(j).reshape(len(idx), N)
        p, n = model.points[j], model.normals[j]
        w = (d < cuts[it]).astype(np.float64)
        r = np.einsum("sni,sni->sn", x - p, n)
        J = np.concatenate([np.cross(x, n), n], axis=-1)  # d r / d (omega, v)
        A = np.einsum("sn,sni,snj->sij", w, J, J) + 1e-9 * np.eye(6)
        b = -np.einsum("sn,sni,sn->si", w, J, r)
        cnt = w.sum(axis=1)
        rmse[idx] = np.where(cnt >= 6, np.sqrt((w * r * r).sum(1) / np.maximum(cnt, 1)), np.inf)
        ok = cnt >= 6
        delta = np.zeros((len(idx), 6))
        if ok.any():
            delta[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
        # x' = dR x + dv (model frame)  =>  scene->model T' = dT T; model->camera = T'^-1
        dR = _small_rotation(delta[:, :3])
        dv = delta[:, 3:]
        Rinv = np.einsum("sij,skj->sik", dR, R[idx])  # dR R^T
        tinv = np.einsum("sij,sj->si", dR, -np.einsum("sji,sj->si", R[idx], t[idx])) + dv
        R[idx] = np.swapaxes(Rinv, 1, 2)
        t[idx] = -np.einsum("sij,sj->si", R[idx], tinv)
        step = np.linalg.norm(delta, axis=1)
        active[idx[(step < tol) | ~ok]] = False
    return R, t, rmse
