"""The group algebra of discrete symmetries: checking, de-duplicating and closing a set of
rigid transforms (model frame, metres) into a finite group, and the orders of its elements.

:class:`~u6d_bench.symmetry.spec.SymmetrySpec`'s constructors call these; they are plain
functions over ``(K, 3, 3)`` rotation and ``(K, 3)`` translation stacks.
"""

from __future__ import annotations

import warnings

import numpy as np

from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.geometry.transforms import (
    compose,
    orthonormality_error,
    orthonormalize,
    rotation_angle,
)

#: Entries of a rotation may be off by this much after BOP's 6-decimal rounding.
ROUNDING_TOL = 1e-5
#: Beyond this a "rotation" is rejected rather than repaired.
REPAIR_TOL = 1e-3
#: Two elements are the same symmetry within these tolerances (closure checks). Loose on
#: purpose: published annotations are approximate (LM-O glue's half-turn is 1.5 degrees off,
#: so its square is a 3 degree rotation that must count as the identity).
SAME_ROT_RAD = 0.1
SAME_T_M = 0.002
#: Completion stops here: a finite rotation group this large is not an annotation.
MAX_GROUP = 240


def as_transforms(transforms, obj) -> np.ndarray:
    T = np.asarray(transforms, dtype=np.float64)
    if T.size == 0:
        return np.zeros((0, 4, 4))
    if T.ndim == 2 and T.shape == (4, 4):
        T = T[None]
    if T.ndim == 2 and T.shape[1] == 16:
        T = T.reshape(-1, 4, 4)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise U6DError(
            f"discrete symmetries must be 4x4 matrices, got shape {T.shape}",
            obj=obj,
            hint="give a list of 4x4 [R t; 0 0 0 1] matrices (or 16-number row-major lists).",
        )
    if not np.isfinite(T).all():
        raise U6DError("discrete symmetry contains NaN or inf", obj=obj)
    return T


def same_elements(Ra, ta, Rb, tb) -> np.ndarray:
    """Pairwise "same element" test between two stacks: (A, B) bool."""
    rel = np.einsum("aji,bjk->abik", Ra, Rb)  # Ra^T Rb
    ang = rotation_angle(rel)
    dt = np.linalg.norm(ta[:, None, :] - tb[None, :, :], axis=-1)
    return (ang < SAME_ROT_RAD) & (dt < SAME_T_M)


def element_orders(R: np.ndarray, max_order: int = 1000) -> np.ndarray:
    """Order of each rotation (smallest k with R^k = I within SAME_ROT_RAD), from its angle.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> from u6d_bench.symmetry.group import element_orders
    >>> z = np.array([0.0, 0.0, 1.0])
    >>> element_orders(np.stack([np.eye(3), rotation_about_axis(z, np.pi / 2)])).tolist()
    [1, 4]
    """
    ang = rotation_angle(R) / (2.0 * np.pi)
    tol = SAME_ROT_RAD / (2.0 * np.pi)
    out = np.full(len(R), max_order, dtype=np.int64)
    for k in range(1, max_order + 1):
        hit = (np.abs(ang * k - np.round(ang * k)) < tol) & (out == max_order)
        out[hit] = k
        if (out < max_order).all():
            break
    out[rotation_angle(R) < SAME_ROT_RAD] = 1
    return out


def checked_rotations(R: np.ndarray, obj) -> np.ndarray:
    err = orthonormality_error(R)
    det = np.linalg.det(R)
    bad = np.flatnonzero((err > REPAIR_TOL) | (det <= 0))
    if len(bad):
        i = int(bad[0])
        raise U6DError(
            f"discrete symmetry {i} is not a proper rotation "
            f"(orthonormality error {err[i]:.2e}, det {det[i]:+.4f})",
            obj=obj,
            hint="a symmetry must be a rotation (det +1); reflections are not rigid motions.",
        )
    fix = np.flatnonzero(err > ROUNDING_TOL)
    if len(fix):
        warnings.warn(
            U6DWarning(
                f"object {obj}: re-orthonormalised discrete symmetries {fix.tolist()} "
                f"(max orthonormality error {err[fix].max():.2e} exceeds rounding)"
            ),
            stacklevel=3,
        )
    return orthonormalize(R)


def with_identity_first(R, t):
    is_id = (rotation_angle(R) < SAME_ROT_RAD) & (np.linalg.norm(t, axis=1) < SAME_T_M)
    R, t = R[~is_id], t[~is_id]
    return np.concatenate([np.eye(3)[None], R]), np.concatenate([np.zeros((1, 3)), t])


def dedupe(R, t):
    if len(R) <= 1:
        return R, t
    same = same_elements(R, t, R, t)
    keep = ~np.triu(same, k=1).any(axis=0)
    return R[keep], t[keep]


def close_group(R, t, *, obj, complete: bool, warn: bool = True):
    start = len(R)
    while True:
        Rp, tp = compose(R[:, None], t[:, None], R[None, :], t[None, :])
        Rp, tp = Rp.reshape(-1, 3, 3), tp.reshape(-1, 3)
        new = ~same_elements(Rp, tp, R, t).any(axis=1)
        if not new.any():
            break
        Rn, tn = dedupe(Rp[new], tp[new])
        if not complete:
            raise U6DError(
                f"discrete symmetries are not closed under composition: {len(Rn)} products "
                "are missing",
                obj=obj,
                hint="list every element of the group, or allow completion.",
            )
        R, t = np.concatenate([R, orthonormalize(Rn)]), np.concatenate([t, tn])
        if len(R) > MAX_GROUP:
            raise U6DError(
                f"completing the discrete symmetries gives more than {MAX_GROUP} elements: "
                "they do not form a finite group",
                obj=obj,
                hint="check the annotated angles; a near-continuous set should be a "
                "continuous axis.",
            )
    if warn and len(R) > start:
        added = [f"{np.degrees(a):.1f} deg" for a in rotation_angle(R[start:])]
        warnings.warn(
            U6DWarning(
                f"object {obj}: discrete symmetries were not closed under composition; "
                f"added {len(R) - start} element(s) (rotations by {', '.join(added)})"
            ),
            stacklevel=3,
        )
    return R, t
