"""Rigid transforms over batches: composition, rotation checks, axis-angle.

Conventions: ``R`` has shape (..., 3, 3), ``t`` (..., 3); a pose maps model points to
camera points, ``x_cam = R @ x_model + t``. 4x4 homogeneous matrices appear only at file
boundaries (BOP ``symmetries_discrete``) and in :class:`~u6d_bench.symmetry.SymmetrySpec`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def transform_points(R: np.ndarray, t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply poses to points.

    Parameters
    ----------
    R : (..., 3, 3) float
    t : (..., 3) float
    points : (N, 3) float

    Returns
    -------
    (..., N, 3) float
        ``points @ R^T + t`` for every pose in the batch.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    return np.einsum("...ij,nj->...ni", R, np.asarray(points, dtype=np.float64)) + t[..., None, :]


def compose(R_a: np.ndarray, t_a: np.ndarray, R_b: np.ndarray, t_b: np.ndarray):
    """Return ``A ∘ B`` (apply B first): ``R = R_a R_b``, ``t = R_a t_b + t_a``."""
    R = np.matmul(R_a, R_b)
    t = np.einsum("...ij,...j->...i", R_a, t_b) + t_a
    return R, t


def invert(R: np.ndarray, t: np.ndarray):
    """Inverse rigid transform: ``R^T``, ``-R^T t``."""
    Rt = np.swapaxes(R, -1, -2)
    return Rt, -np.einsum("...ij,...j->...i", Rt, t)


def to_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Stack ``R`` (...,3,3) and ``t`` (...,3) into homogeneous (...,4,4) matrices."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def from_matrix(T: np.ndarray):
    """Split homogeneous (...,4,4) matrices into ``R`` (...,3,3) and ``t`` (...,3)."""
    T = np.asarray(T, dtype=np.float64)
    return T[..., :3, :3].copy(), T[..., :3, 3].copy()


def stacked_transform(points: np.ndarray, A: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``A_b x_n + c_b`` for every pose b and point n, as one GEMM.

    Returns an (N, b, 3) array (point-major, which keeps each point's queries adjacent).
    """
    b = len(A)
    M = np.ascontiguousarray(np.swapaxes(A, 1, 2)).transpose(1, 0, 2).reshape(3, 3 * b)
    out = (points @ M).reshape(len(points), b, 3)
    out += c[None]
    return out


def rotation_about_axis(axis: ArrayLike, angle: ArrayLike) -> np.ndarray:
    """Rodrigues rotation matrices.

    Parameters
    ----------
    axis : (3,) or (..., 3) float
        Rotation axis; normalised here.
    angle : float or (...,) float
        Angle in radians (right-hand rule).

    Returns
    -------
    (..., 3, 3) float
    """
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, dtype=np.float64)
    shape = np.broadcast_shapes(axis.shape[:-1], angle.shape)
    axis = np.broadcast_to(axis, shape + (3,))
    c = np.cos(angle)[..., None, None]
    s = np.sin(angle)[..., None, None]
    K = skew(axis)
    outer = axis[..., :, None] * axis[..., None, :]
    eye = np.broadcast_to(np.eye(3), shape + (3, 3))
    return c * eye + s * K + (1.0 - c) * outer


def rotation_about_line(
    axis: ArrayLike, point: ArrayLike, angle: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation by ``angle`` about the line through ``point`` along ``axis``.

    Returns ``R`` (...,3,3) and ``t`` (...,3) with ``x -> R x + t`` fixing the line.
    """
    R = rotation_about_axis(axis, angle)
    point = np.asarray(point, dtype=np.float64)
    t = point - np.einsum("...ij,j->...i", R, point)
    return R, t


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]_x`` of shape (..., 3, 3)."""
    v = np.asarray(v, dtype=np.float64)
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    return K


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle in radians of each matrix in (..., 3, 3), robust near 0 and pi."""
    R = np.asarray(R, dtype=np.float64)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    # The antisymmetric part gives sin accurately where cos is near +-1.
    w = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin = np.linalg.norm(w, axis=-1) / 2.0
    return np.arctan2(sin, np.clip(cos, -1.0, 1.0))


def orthonormality_error(R: np.ndarray) -> np.ndarray:
    """Max absolute entry of ``R^T R - I`` for each matrix in (..., 3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    E = np.matmul(np.swapaxes(R, -1, -2), R) - np.eye(3)
    return np.abs(E).max(axis=(-2, -1))


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """True where ``R`` is orthonormal within ``tol`` and has determinant +1."""
    R = np.asarray(R, dtype=np.float64)
    finite = np.isfinite(R).all(axis=(-2, -1))
    with np.errstate(invalid="ignore"):
        ok = (orthonormality_error(np.where(finite[..., None, None], R, 0.0)) <= tol) & (
            np.linalg.det(np.where(finite[..., None, None], R, 0.0)) > 0
        )
    return ok & finite


#: The rule for rotations read from files (result files and dataset GT), in one place.
#: Up to this deviation (max |R^T R - I|) a matrix is a rotation written with rounding
#: (6 decimals, float32): accepted without a word.
ROTATION_ROUNDING_TOL = 1e-5
#: Up to this deviation a matrix is still a rotation by BOP's reading (BOP's own GT-derived
#: files and LM-O's GT are off by up to ~1e-2): accepted with a warning that names the line
#: and the deviation, and projected to the nearest rotation (SVD) for our metrics.
#: Beyond it, or with det <= 0 (a reflection), it is not a rotation by any reading: refused.
ROTATION_MAX_DEVIATION = 0.05


def rotation_deviation(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``max |R^T R - I|`` and ``det R`` of (n, 3, 3) matrices, by explicit formulas.

    Elementwise over all rows (several times faster than batched matmul / det on the
    10^6-row result files). Non-finite matrices give non-finite values.
    """
    R = np.asarray(R, dtype=np.float64)
    c = [R[:, :, j] for j in range(3)]  # columns, each (n, 3)
    err = np.zeros(len(R))
    for i in range(3):
        for j in range(i, 3):
            d = np.einsum("ni,ni->n", c[i], c[j]) - (1.0 if i == j else 0.0)
            np.maximum(err, np.abs(d), out=err)
    bad = ~np.isfinite(R).all(axis=(1, 2))
    err[bad] = np.inf
    det = np.einsum("ni,ni->n", c[0], np.cross(c[1], c[2]))
    return err, det


def read_rotation_rule(deviation: np.ndarray, det: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which read matrices are refused and which are accepted with a warning.

    Parameters
    ----------
    deviation, det : (n,) float
        From :func:`rotation_deviation`.

    Returns
    -------
    refused : (n,) bool
        Not a rotation by any reading: non-finite, ``deviation > ROTATION_MAX_DEVIATION``
        or ``det <= 0``.
    warned : (n,) bool
        Accepted, but off by more than rounding (``ROTATION_ROUNDING_TOL``): say the line
        and the deviation, and use :func:`orthonormalize`'d matrices.
    """
    with np.errstate(invalid="ignore"):
        refused = ~np.isfinite(deviation) | (deviation > ROTATION_MAX_DEVIATION) | ~(det > 0)
        warned = ~refused & (deviation > ROTATION_ROUNDING_TOL)
    return refused, warned


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest proper rotation (Frobenius norm) via SVD, for (..., 3, 3)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    d = np.sign(np.linalg.det(np.matmul(U, Vt)))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return np.matmul(U, Vt)


def random_rotations(n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
    """``n`` uniformly distributed rotations (Haar measure), shape (n, 3, 3)."""
    rng = np.random.default_rng(rng)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return quaternion_to_matrix(q)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from unit quaternions ``(w, x, y, z)``, shape (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def axis_of_rotation(R: np.ndarray) -> np.ndarray:
    """Unit rotation axis of each (..., 3, 3) matrix (arbitrary for the identity)."""
    R = np.asarray(R, dtype=np.float64)
    w = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    n = np.linalg.norm(w, axis=-1, keepdims=True)
    # Near pi the antisymmetric part vanishes: use the column of R + I with the largest norm.
    S = R + np.eye(3)
    cols = np.swapaxes(S, -1, -2)
    idx = np.argmax(np.linalg.norm(cols, axis=-1), axis=-1)
    near_pi = np.take_along_axis(cols, idx[..., None, None], axis=-2)[..., 0, :]
    near_pi = near_pi / np.maximum(np.linalg.norm(near_pi, axis=-1, keepdims=True), 1e-300)
    small = n[..., 0] < 1e-6
    out = np.where(small[..., None], near_pi, w / np.maximum(n, 1e-300))
    return out
