"""Axis refinement: point-to-plane ICP of a candidate symmetry, then snapping its angle.

A candidate axis from moments or face normals is off by noise; the symmetry it stands for
is a rigid motion that maps the surface onto itself, so ICP from the candidate transform
converges to it. The refined transform's screw axis gives the direction and a point, and
the angle is snapped back to exactly ``2 pi / n``.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.geometry.transforms import (
    axis_of_rotation,
    orthonormalize,
    rotation_about_axis,
    rotation_about_line,
    rotation_angle,
)
from u6d_bench.symmetry.annotate.verification import Verifier


def icp(verifier: Verifier, R: np.ndarray, t: np.ndarray, *, n: int = 600, iters: int = 6):
    """Point-to-plane ICP of one transform of the probes onto the reference surface.

    Parameters
    ----------
    verifier : Verifier
    R : (3, 3) float
    t : (3,) float, metres
    n : int
        Probe points used.
    iters : int

    Returns
    -------
    R, t : refined transform.
    """
    X = verifier.probes.points[:n]
    ref = verifier.ref
    R, t = R.copy(), t.copy()
    for _ in range(iters):
        Y = X @ R.T + t
        d, idx = ref.tree.query(Y)
        q, nrm = ref.points[idx], ref.normals[idx]
        r = np.einsum("ni,ni->n", Y - q, nrm)
        # Trim: far points belong to parts the candidate does not map yet.
        keep = d < max(3.0 * np.median(d), 2.0 * verifier.tol)
        if np.count_nonzero(keep) < 12:
            break
        A = np.concatenate([np.cross(Y[keep], nrm[keep]), nrm[keep]], axis=1)
        x, *_ = np.linalg.lstsq(A, -r[keep], rcond=None)
        w, dt = x[:3], x[3:]
        ang = np.linalg.norm(w)
        dR = rotation_about_axis(w, ang) if ang > 1e-12 else np.eye(3)
        R = orthonormalize(dR @ R)
        t = dR @ t + dt
        if ang < 1e-6 and np.linalg.norm(dt) < 1e-4 * verifier.tol:
            break
    return R, t


def screw_axis(R: np.ndarray, t: np.ndarray):
    """Direction, a point on the axis (closest to the origin) and angle of ``x -> R x + t``."""
    a = axis_of_rotation(R)
    ang = float(rotation_angle(R))
    # (I - R) p = t restricted to the plane normal to a: least squares, minimal norm.
    p, *_ = np.linalg.lstsq(np.eye(3) - R, t - a * (a @ t), rcond=None)
    p = p - a * (a @ p)
    return a, p, ang


def refine_rotation(verifier: Verifier, axis, point, order: int, *, n: int = 600):
    """Refine an axis of order ``order`` (rotation by 2 pi / order) through ``point``.

    Returns
    -------
    axis (3,), point (3,) : the refined line, metres.
    """
    R0, t0 = rotation_about_line(axis, point, 2 * np.pi / order)
    R, t = icp(verifier, R0, t0, n=n)
    a, p, ang = screw_axis(R, t)
    if abs(ang - 2 * np.pi / order) > 0.5 * np.pi / order:
        return np.asarray(axis, float), np.asarray(point, float)  # ICP went elsewhere
    if a @ axis < 0:
        a = -a
    return a, p


def refine_continuous(verifier: Verifier, axis, point, angle: float = 1.0, *, n: int = 600):
    """Refine a continuous axis with ICP of a rotation by ``angle`` (the angle may drift)."""
    R0, t0 = rotation_about_line(axis, point, angle)
    R, t = icp(verifier, R0, t0, n=n)
    a, p, ang = screw_axis(R, t)
    if ang < 0.2 * angle:
        return np.asarray(axis, float), np.asarray(point, float)
    if a @ axis < 0:
        a = -a
    return a, p
