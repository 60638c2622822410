"""The symmetric copy of the ground truth that IADD compares an estimate with.

IADD is ``min_S mean_x || P_e x - P_g S x ||`` over the object's symmetry set; this module
returns the minimising ``S`` (and the pose ``P_g ∘ S``) so that an overlay can show why
ADD and IADD differ. By case of the spec: none -> the identity; a finite group -> the
element with the smallest mean distance; a continuous axis -> the discrete element and
the turn angle of :mod:`u6d_bench.metrics.axis`'s exact minimiser; a sphere -> the
rotation about the centre that aligns the GT's orientation with the estimate's.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.geometry.transforms import compose, rotation_about_line
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec


def _mean_dist(R_e, t_e, R_g, t_g, pts) -> np.ndarray:
    """ADD per pose pair (B,) metres; broadcasting over leading axes."""
    pe = np.einsum("...ij,nj->...ni", R_e, pts) + t_e[..., None, :]
    pg = np.einsum("...ij,nj->...ni", R_g, pts) + t_g[..., None, :]
    return np.linalg.norm(pe - pg, axis=-1).mean(axis=-1)


def iadd_symmetry(R_e, t_e, R_g, t_g, points, spec: SymmetrySpec):
    """The symmetry ``S = [R_S | t_S]`` (model frame) minimising IADD, per pose pair.

    Parameters
    ----------
    R_e, R_g : (B, 3, 3) float
    t_e, t_g : (B, 3) float, metres
    points : (N, 3) float
        Evaluation points, model frame, metres.
    spec : SymmetrySpec

    Returns
    -------
    R_S : (B, 3, 3) float
    t_S : (B, 3) float, metres
        ``P_g ∘ S`` (``R_g R_S``, ``R_g t_S + t_g``) is the nearest symmetric copy; its ADD
        to the estimate equals IADD (exactly for cases 1-3; for a sphere when the points'
        centroid is the centre).
    """
    R_e, R_g = np.asarray(R_e, dtype=np.float64), np.asarray(R_g, dtype=np.float64)
    t_e, t_g = np.asarray(t_e, dtype=np.float64), np.asarray(t_g, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    B = len(R_e)
    case = spec.case
    if case == SymmetryCase.NONE:
        return np.repeat(np.eye(3)[None], B, 0), np.zeros((B, 3))
    if case == SymmetryCase.FINITE:
        Rg, tg = compose(R_g[:, None], t_g[:, None], spec.R[None], spec.t[None])  # (B, K)
        d = _mean_dist(R_e[:, None], t_e[:, None], Rg, tg, pts)
        k = np.argmin(d, axis=1)
        return spec.R[k].copy(), spec.t[k].copy()
    if case == SymmetryCase.SPHERE:
        c = np.asarray(spec.sphere_center, dtype=np.float64)
        R_S = np.swapaxes(R_g, 1, 2) @ R_e  # R_g R_S = R_e
        t_S = c - R_S @ c  # rotation about the centre
        return R_S, t_S
    return _axis_symmetry(R_e, t_e, R_g, t_g, pts, spec)


def _axis_symmetry(R_e, t_e, R_g, t_g, pts, spec):
    from u6d_bench.metrics._common import point_scale
    from u6d_bench.metrics.axis import minimise, polish
    from u6d_bench.metrics.iadd import REL_TOL, axis_problems

    problems, group = axis_problems(R_e, t_e, R_g, t_g, pts, spec)
    K = len(spec.R)
    B = len(R_e)
    _, theta, _ = minimise(problems, group, B, "mean", REL_TOL * point_scale(pts))
    val, theta = polish(problems, theta, "mean")
    k = np.argmin(val.reshape(B, K), axis=1)
    th = theta.reshape(B, K)[np.arange(B), k]
    Ra, ta = rotation_about_line(spec.axis, spec.axis_point, th)
    # S = Rot(theta) ∘ D_k: x -> Ra (R_k x + t_k) + ta.
    return compose(Ra, ta, spec.R[k], spec.t[k])


def nearest_symmetric_pose(R_e, t_e, R_g, t_g, points, spec: SymmetrySpec):
    """``P_g ∘ S`` for the IADD-minimising ``S``: ``(R (B, 3, 3), t (B, 3) metres)``."""
    R_S, t_S = iadd_symmetry(R_e, t_e, R_g, t_g, points, spec)
    return compose(np.asarray(R_g, dtype=np.float64), np.asarray(t_g, dtype=np.float64),
                   R_S, t_S)
