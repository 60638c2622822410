"""Rotation and translation errors (BOP's ``re`` / ``te``), symmetry-aware.

``re = min_S angle(R_e, R_g R_S)`` in degrees and ``te = min_S || t_e - (R_g t_S + t_g) ||``
in metres; each minimum is taken over the symmetry set on its own (the element that
minimises one need not minimise the other). Without a spec both are BOP's plain errors.
For a continuous axis the minima over the turn angle have closed forms (no sampling):
the trace ``tr(M Rot(theta)^T)`` is ``A cos theta + B sin theta + C``, and the translation
of ``Rot(theta) ∘ D`` runs along a circle about the axis. For a sphere every rotation is a
symmetry (``re = 0``) and the translations fill a sphere about the centre. ``te`` under a
symmetry depends on where the model origin is (the translation of ``P_g ∘ S`` moves with
it); BOP's ``te`` takes no symmetry.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.geometry.transforms import rotation_about_axis, rotation_angle, skew
from u6d_bench.metrics._common import check_rotations, check_translations
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec


def re(R_e, R_g, spec: SymmetrySpec | None = None, continuous_steps=None) -> np.ndarray:
    """Rotation error in degrees (BOP ``re``; lower is better).

    Parameters
    ----------
    R_e, R_g : (B, 3, 3) float
    spec : SymmetrySpec, optional
        Minimise over its elements (exactly over a continuous axis or sphere).
    continuous_steps : int, optional
        Sample continuous symmetries at this many angles instead (BOP-style).

    Returns
    -------
    (B,) float
        Degrees in [0, 180].

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import re
    >>> from u6d_bench.symmetry import SymmetrySpec
    >>> tilt = rotation_about_axis(np.array([1.0, 0.0, 0.0]), np.radians(5.0))[None]
    >>> re(tilt, R_g).round(6)  # degrees
    array([5.])
    >>> re(half_turn, R_g, SymmetrySpec.continuous([0, 0, 1])).round(6)
    array([0.])
    """
    R_e = check_rotations(R_e, "R_e")
    R_g = check_rotations(R_g, "R_g")
    A = np.swapaxes(R_g, 1, 2) @ R_e  # R_g^T R_e; angle(R_e, R_g R_S) = angle(A R_S^T)
    if spec is None:
        return np.degrees(rotation_angle(A))
    if spec.case == SymmetryCase.SPHERE and continuous_steps is None:
        return np.zeros(len(A))
    if spec.case == SymmetryCase.AXIS and continuous_steps is None:
        a = spec.axis
        assert a is not None  # case 3 always has an axis
        best = np.full(len(A), np.inf)
        for Rk in spec.R:
            # angle(A (Rot_theta Rk)^T) = angle(M Rot_theta^T), M = A Rk^T.
            M = A @ Rk.T
            aMa = np.einsum("i,bij,j->b", a, M, a)
            tr = np.trace(M, axis1=1, axis2=2)
            Bc = np.einsum("bij,ji->b", M, skew(a))  # tr(M [a]_x)
            # tr(M Rot(-theta)) = aMa + (tr - aMa) cos(theta) - Bc sin(theta): maximise.
            theta = np.arctan2(-Bc, tr - aMa)
            Rt = rotation_about_axis(a, theta)
            ang = rotation_angle(M @ np.swapaxes(Rt, 1, 2))
            best = np.minimum(best, ang)
        return np.degrees(best)
    Rs, _ = spec.elements(continuous_steps)
    ang = rotation_angle(A[:, None] @ np.swapaxes(Rs, 1, 2)[None])
    return np.degrees(ang.min(axis=1))


def te(R_e, t_e, R_g, t_g, spec: SymmetrySpec | None = None, continuous_steps=None):
    """Translation error in metres (BOP ``te``; lower is better).

    Parameters
    ----------
    R_e, R_g : (B, 3, 3) float
        Rotations (only ``R_g`` matters: it carries the symmetries' translations).
    t_e, t_g : (B, 3) float
        Metres.
    spec, continuous_steps
        As :func:`re`.

    Returns
    -------
    (B,) float
        Metres.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import te
    >>> te(R_g, t_g + [0.003, 0.004, 0.0], R_g, t_g).round(6)  # metres
    array([0.005])
    """
    R_e = check_rotations(R_e, "R_e")
    R_g = check_rotations(R_g, "R_g")
    t_e = check_translations(t_e, "t_e", len(R_e))
    t_g = check_translations(t_g, "t_g", len(R_e))
    if spec is None:
        return np.linalg.norm(t_e - t_g, axis=1)
    # In the ground truth's model frame: || c - t_S ||, c = R_g^T (t_e - t_g).
    c = np.einsum("bji,bj->bi", R_g, t_e - t_g)
    if spec.case == SymmetryCase.SPHERE and continuous_steps is None:
        c0 = spec.sphere_center
        assert c0 is not None  # case 4 always has a centre
        # t_S = c0 - R c0 over all rotations R: a sphere of radius |c0| about c0.
        return np.abs(np.linalg.norm(c - c0, axis=1) - np.linalg.norm(c0))
    if spec.case == SymmetryCase.AXIS and continuous_steps is None:
        a, p0 = spec.axis, spec.axis_point
        w = c - p0
        best = np.full(len(c), np.inf)
        for tk in spec.t:
            # t_S = p0 + Rot_theta (t_k - p0): a circle about the axis.
            v = tk - p0
            wa, va = w @ a, v @ a
            w_perp = np.linalg.norm(w - wa[:, None] * a, axis=1)
            v_perp = np.linalg.norm(v - va * a)
            best = np.minimum(best, np.hypot(wa - va, w_perp - v_perp))
        return best
    _, ts = spec.elements(continuous_steps)
    return np.linalg.norm(c[:, None] - ts[None], axis=2).min(axis=1)
