"""Input checks and batching shared by the pose-error functions.

``stacked_transform`` (from :mod:`u6d_bench.geometry.transforms`) is re-exported here.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import orthonormality_error, stacked_transform

__all__ = ["CHUNK_PAIRS", "ROT_TOL", "check_points", "check_poses", "check_rotations",
           "check_translations", "chunks", "point_scale", "relative_pose", "stacked_transform"]

#: Work arrays hold about this many (pose, point) pairs; peak memory is a small multiple
#: of 8 x 3 x this many bytes (~100 MB), whatever the batch size.
CHUNK_PAIRS = 2_000_000
#: A rotation may be off orthonormal by this much (results files round to ~1e-6).
ROT_TOL = 1e-4


def check_rotations(R, name: str) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape == (3, 3):
        R = R[None]
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise U6DError(
            f"{name} must have shape (B, 3, 3), got {R.shape}",
            hint="stack one 3x3 rotation matrix per pose.",
        )
    bad = ~np.isfinite(R).all(axis=(1, 2))
    if bad.any():
        raise U6DError(
            f"{name}[{int(np.flatnonzero(bad)[0])}] contains NaN or inf",
            hint="drop or fix that pose before scoring.",
        )
    err = orthonormality_error(R)
    det = np.linalg.det(R)
    bad = (err > ROT_TOL) | (det <= 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise U6DError(
            f"{name}[{i}] is not a rotation (orthonormality error {err[i]:.1e}, "
            f"det {det[i]:+.3f}); {int(bad.sum())} such pose(s)",
            hint="orthonormalise the matrices (u6d_bench.geometry.orthonormalize) or fix the "
            "estimator; a reflection is never a valid pose.",
        )
    return R


def check_translations(t, name: str, B: int) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    if t.shape == (3,):
        t = t[None]
    if t.shape == (B, 3, 1):
        t = t[..., 0]
    if t.shape != (B, 3):
        raise U6DError(
            f"{name} must have shape ({B}, 3), got {t.shape}",
            hint="give one translation (metres) per pose, matching the rotations.",
        )
    bad = ~np.isfinite(t).all(axis=1)
    if bad.any():
        raise U6DError(
            f"{name}[{int(np.flatnonzero(bad)[0])}] contains NaN or inf",
            hint="drop or fix that pose before scoring.",
        )
    return t


def check_points(points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise U6DError(
            f"points must have shape (N, 3) with N >= 1, got {p.shape}",
            hint="pass the object's evaluation points in metres, model frame.",
        )
    if not np.isfinite(p).all():
        raise U6DError("points contain NaN or inf", hint="clean the model's evaluation points.")
    return p


def check_poses(R_e, t_e, R_g, t_g, points):
    """Validate and normalise a batch: returns float64 arrays (B,3,3), (B,3), ..., (N,3)."""
    R_e = check_rotations(R_e, "R_e")
    R_g = check_rotations(R_g, "R_g")
    if len(R_e) != len(R_g):
        raise U6DError(
            f"R_e has {len(R_e)} poses but R_g has {len(R_g)}",
            hint="pair every estimate with its ground truth (same batch length).",
        )
    t_e = check_translations(t_e, "t_e", len(R_e))
    t_g = check_translations(t_g, "t_g", len(R_e))
    return R_e, t_e, R_g, t_g, check_points(points)


def chunks(B: int, N: int, per_pair: int = 1):
    """Slices over a batch of B poses so that each holds ~CHUNK_PAIRS/per_pair pairs."""
    step = max(1, CHUNK_PAIRS // max(1, N * per_pair))
    for s in range(0, B, step):
        yield slice(s, min(B, s + step))


def relative_pose(R_a, t_a, R_b, t_b):
    """``A^-1 ∘ B`` for stacks: maps B's model frame into A's (``R_a^T R_b``, ...)."""
    Rt = np.swapaxes(R_a, -1, -2)
    return Rt @ R_b, np.einsum("bij,bj->bi", Rt, t_b - t_a)


def point_scale(points: np.ndarray) -> float:
    """Largest distance of a point from the centroid (<= the diameter), metres."""
    r = np.linalg.norm(points - points.mean(axis=0), axis=1).max()
    return float(r) if r > 0 else 1.0
