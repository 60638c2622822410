"""IADD: the infimum of ADD over every pose equivalent to the ground truth (metres).

``IADD(P_e, P_g) = inf_{S in G} mean_x || P_e x - P_g S x ||`` with the infimum *outside*
the mean (the paper's text and the authors' code; its typeset formula puts it inside,
which would be ADD-S-like). By the paper's four cases of the symmetry group ``G``:

1. no symmetry: ``IADD = ADD``;
2. a finite group: the minimum over the group (``= ACPD``);
3. a continuous axis, with or without discrete flips: for each discrete element the
   objective is a 1-D function of the turn angle, minimised *exactly* (to within
   ``1e-9`` x the object's size) by :mod:`u6d_bench.metrics.axis`'s branch and bound
   (compiled per pose by :mod:`u6d_bench.metrics._axis_numba` when numba is installed,
   see :func:`u6d_bench.geometry.jit.use_numba`; same values to rounding);
4. a sphere: the distance between the estimated and true centres, ``|| P_e c - P_g c ||``.
   It is the infimum over all rotations about ``c`` exactly when the evaluation points'
   centroid is ``c`` (Jensen: ``mean ||Q y + w|| >= ||Q mean(y) + w|| = ||w||``); with the
   centroid off by ``delta`` the true infimum lies in ``[IADD - 2 delta, IADD]``. The
   condition is checked and a :class:`~u6d_bench.errors.U6DWarning` quantifies a violation.

``continuous_steps=n`` gives the paper's *sampled* variant instead (the authors' code uses
30 angles): the minimum over ``spec.elements(n)``, an upper bound that tends to the exact
value from above as ``n`` grows.
"""

from __future__ import annotations

import warnings

import numpy as np

from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.geometry.jit import KERNEL_LOCK, use_numba
from u6d_bench.metrics import axis as _axis
from u6d_bench.metrics._common import (
    check_poses,
    chunks,
    point_scale,
    relative_pose,
    stacked_transform,
)
from u6d_bench.metrics.distances import _sym_point_distances, add
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

#: Relative accuracy of the exact continuous minimum (times the object's radius).
REL_TOL = 1e-9
#: Sphere objects: warn when 2 x (centroid offset) exceeds this fraction of the radius.
SPHERE_CENTER_TOL = 1e-3


def _check_spec(spec) -> SymmetrySpec:
    if not isinstance(spec, SymmetrySpec):
        raise U6DError(
            f"spec must be a SymmetrySpec, got {type(spec).__name__}",
            hint="use SymmetrySpec.none() for an object without symmetry.",
        )
    return spec


def _ground_truth_side(pts, spec: SymmetrySpec, Q, p0) -> np.ndarray:
    """``v_i^k = Q (R_k x_i + t_k - p0)`` for every discrete element k: (K, N, 3).

    The ground-truth side of the axis problems, the same for every pose.
    """
    return np.einsum("ij,knj->kni", Q, np.einsum("kij,nj->kni", spec.R, pts) + spec.t[:, None] - p0)


def axis_problems(R_e, t_e, R_g, t_g, pts, spec: SymmetrySpec):
    """The 1-D problems of a case-3 spec for a chunk of poses.

    Returns ``(problems, group)``: one problem per (pose, discrete element).
    """
    assert spec.axis is not None, "axis_problems needs a case-3 spec"
    Q = _axis.axis_basis(spec.axis)
    p0 = np.asarray(spec.axis_point, dtype=np.float64)
    A, c = relative_pose(R_g, t_g, R_e, t_e)
    b = len(A)
    Uq = stacked_transform(pts, Q[None] @ A, (c - p0) @ Q.T)  # (N, b, 3)
    Uq = np.ascontiguousarray(Uq.transpose(1, 0, 2))  # (b, N, 3)
    V = _ground_truth_side(pts, spec, Q, p0)
    K = len(V)
    U_p = np.repeat(Uq, K, axis=0)
    V_p = np.tile(V, (b, 1, 1))
    group = np.repeat(np.arange(b), K)
    return _axis.AxisProblems(U_p, V_p), group


def axis_min(R_e, t_e, R_g, t_g, pts, spec, kind: str, compiled=None) -> np.ndarray:
    """Exact min over the continuous set of mean distance ("mean") or max distance ("max").

    Parameters
    ----------
    R_e, t_e, R_g, t_g : (B, 3, 3), (B, 3), (B, 3, 3), (B, 3) float
        Checked poses, metres.
    pts : (N, 3) float
        Evaluation points, model frame, metres.
    spec : SymmetrySpec
        A case-3 spec (continuous axis, optional discrete flips).
    kind : "mean" or "max"
        IADD's mean distance, or exact MSSD's max distance.
    compiled : bool, optional
        Run the compiled kernel ("mean" only). Default: when :func:`use_numba` says so.

    Returns
    -------
    (B,) float
        Metres. Both implementations give the same values to floating-point rounding.
    """
    if compiled is None:
        # A pose's axis search costs a few ADDs: weigh its work accordingly.
        compiled = kind == "mean" and use_numba(3 * len(R_e) * len(pts) * len(spec.R))
    if compiled:
        return _axis_mean_min_numba(R_e, t_e, R_g, t_g, pts, spec)
    K = len(spec.R)
    tol = REL_TOL * point_scale(pts)
    out = np.empty(len(R_e))
    # ~10 (P, N) work arrays per problem.
    for s in chunks(len(R_e), len(pts), per_pair=10 * K):
        problems, group = axis_problems(R_e[s], t_e[s], R_g[s], t_g[s], pts, spec)
        U, theta, val = _axis.minimise(problems, group, len(problems) // K, kind, tol)
        # Only problems that can hold their pose's minimum need the precise value (the
        # others' fast value is already above it by more than any rounding).
        near = np.flatnonzero(val <= U[group] * (1 + 1e-6) + 1e-6 * tol / REL_TOL)
        val = val.copy()
        val[near], _ = _axis.polish(problems, theta[near], kind, rows=near)
        best = np.full(len(problems) // K, np.inf)
        np.minimum.at(best, group, val)
        out[s] = best if kind == "mean" else np.sqrt(best)
    return out


def _axis_mean_min_numba(R_e, t_e, R_g, t_g, pts, spec) -> np.ndarray:
    """``axis_min(..., "mean")`` by the compiled per-pose search (metres)."""
    from u6d_bench.metrics import _axis_numba  # numba is optional: import on use only

    scale = point_scale(pts)
    tol = REL_TOL * scale
    Q = _axis.axis_basis(spec.axis)
    p0 = np.asarray(spec.axis_point, dtype=np.float64)
    V = np.ascontiguousarray(_ground_truth_side(pts, spec, Q, p0))
    A, c = relative_pose(R_g, t_g, R_e, t_e)
    B = len(A)
    out = np.empty(B)
    n_open = np.zeros(B, dtype=np.int64)
    overflow = np.zeros(B, dtype=np.bool_)
    cap = _axis_numba.stack_capacity(_axis.MAX_ROUNDS)
    with KERNEL_LOCK:
        _axis_numba.axis_mean_min(
            np.ascontiguousarray(pts), np.ascontiguousarray(A), np.ascontiguousarray(c),
            Q, p0, V, tol, 1e-6 * scale, _axis.NEWTON_STEPS, _axis.MAX_ROUNDS, cap,
            out, n_open, overflow,
        )
    if overflow.any():
        # Never expected (see stack_capacity); the numpy search has no stack to overflow.
        s = np.flatnonzero(overflow)
        out[s] = axis_min(R_e[s], t_e[s], R_g[s], t_g[s], pts, spec, "mean", compiled=False)
        n_open[s] = 0
    if n_open.any():
        warnings.warn(
            U6DWarning(
                f"axis minimisation stopped after {_axis.MAX_ROUNDS} rounds with "
                f"{int(n_open.sum())} open intervals; the values returned are upper bounds"
            ),
            stacklevel=3,
        )
    return out


def sphere_center_distance(R_e, t_e, R_g, t_g, center) -> np.ndarray:
    """``|| P_e c - P_g c ||`` for a batch (metres)."""
    c = np.asarray(center, dtype=np.float64)
    return np.linalg.norm((R_e - R_g) @ c + (t_e - t_g), axis=1)


def check_sphere_centering(pts: np.ndarray, center, metric: str = "iadd") -> float:
    """Warn when the points' centroid is off the sphere centre; returns the offset (m)."""
    delta = float(np.linalg.norm(pts.mean(axis=0) - np.asarray(center)))
    if 2.0 * delta > SPHERE_CENTER_TOL * point_scale(pts):
        warnings.warn(
            U6DWarning(
                f"{metric} for a spherical symmetry is the distance between the sphere "
                f"centres; it equals the infimum over all rotations only when the evaluation "
                f"points' centroid is the centre. Here the centroid is {delta * 1000:.3f} mm "
                f"off, so the infimum may be up to {2000 * delta:.3f} mm lower. Re-centre the "
                "evaluation points (or the sphere centre) to make it exact."
            ),
            stacklevel=3,
        )
    return delta


def iadd(R_e, t_e, R_g, t_g, points, spec: SymmetrySpec, continuous_steps=None) -> np.ndarray:
    """Infimum of ADD over the ground truth's symmetry-equivalent poses (metres).

    Parameters
    ----------
    R_e, R_g : (B, 3, 3) float
        Estimated and ground-truth rotations.
    t_e, t_g : (B, 3) float
        Translations, metres.
    points : (N, 3) float
        Evaluation points, model frame, metres.
    spec : SymmetrySpec
        The object's symmetry (any of the four cases).
    continuous_steps : int, optional
        None (default): exact. ``n``: the paper's sampled variant, the minimum over
        ``spec.elements(n)`` (n angles per continuous axis; the authors use 30).

    Returns
    -------
    (B,) float
        Metres; lower is better, 0 at any symmetry-equivalent ground truth. Properties:
        ``ADD-S <= IADD <= ACPD(any finite subset of G) <= ADD``.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import add, iadd
    >>> from u6d_bench.symmetry import SymmetrySpec
    >>> can = SymmetrySpec.continuous([0, 0, 1])  # any turn about z
    >>> R_e = rotation_about_axis(np.array([0.0, 0.0, 1.0]), 0.7)[None]
    >>> add(R_e, t_g, R_g, t_g, points).round(4), iadd(R_e, t_g, R_g, t_g, points, can).round(6)
    (array([0.0767]), array([0.]))
    >>> iadd(R_e, t_g + [0.0, 0.0, 0.01], R_g, t_g, points, can).round(6)
    array([0.01])
    """
    R_e, t_e, R_g, t_g, pts = check_poses(R_e, t_e, R_g, t_g, points)
    spec = _check_spec(spec)
    if continuous_steps is not None:
        if int(continuous_steps) < 1:
            raise U6DError(f"continuous_steps must be >= 1, got {continuous_steps}")
        Rs, ts = spec.elements(int(continuous_steps))
        return _sym_point_distances(R_e, t_e, R_g, t_g, pts, Rs, ts, "mean")
    case = spec.case
    if case == SymmetryCase.NONE:
        return add(R_e, t_e, R_g, t_g, pts)
    if case == SymmetryCase.FINITE:
        return _sym_point_distances(R_e, t_e, R_g, t_g, pts, spec.R, spec.t, "mean")
    if case == SymmetryCase.AXIS:
        return axis_min(R_e, t_e, R_g, t_g, pts, spec, "mean")
    check_sphere_centering(pts, spec.sphere_center)
    return sphere_center_distance(R_e, t_e, R_g, t_g, spec.sphere_center)
