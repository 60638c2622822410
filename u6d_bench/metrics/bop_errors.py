"""MSSD and MSPD as the BOP toolkit computes them: any 3x3 matrices, an explicit set.

The toolkit's ``pose_error.mssd`` / ``mspd`` transform the model's vertices by the
estimate and by the ground truth composed with each symmetry, in the camera frame, and
take the minimum over the set of the maximum distance. They never check that a matrix
is a rotation: BOP's own GT rotations are rounded (LM-O's are off orthonormality by up to
9.4e-3) and the toolkit uses them as stored. These functions do the same, vectorised, so
that the BOP modes of :mod:`u6d_bench.evaluation.bop` agree with the toolkit decision for
decision. (:func:`u6d_bench.metrics.mssd` works in the ground truth's model frame, which
assumes proper rotations; the two agree to rounding when they are.)

Units are the caller's (BOP: mm and px); nothing here converts.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import stacked_transform

#: (pair x symmetry x point) triples per block: bounds memory (~8 floats each).
BLOCK = 2_000_000


def _check(R_e, t_e, R_g, t_g, pts, Rs, ts):
    R_e, R_g = (np.asarray(a, dtype=np.float64).reshape(-1, 3, 3) for a in (R_e, R_g))
    t_e, t_g = (np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in (t_e, t_g))
    pts = np.asarray(pts, dtype=np.float64)
    Rs = np.asarray(Rs, dtype=np.float64).reshape(-1, 3, 3)
    ts = np.asarray(ts, dtype=np.float64).reshape(-1, 3)
    if not (len(R_e) == len(t_e) == len(R_g) == len(t_g)):
        raise U6DError("R_e, t_e, R_g, t_g must hold the same number of poses")
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise U6DError(f"points must be a non-empty (N, 3) array, got shape {pts.shape}")
    if len(Rs) == 0 or len(Rs) != len(ts):
        raise U6DError("the symmetry set must hold at least the identity, R and t alike")
    for name, a in (("R_e", R_e), ("t_e", t_e), ("R_g", R_g), ("t_g", t_g), ("points", pts)):
        if not np.isfinite(a).all():
            raise U6DError(f"{name} contains NaN or inf")
    return R_e, t_e, R_g, t_g, pts, Rs, ts


def _blocks(B: int, per_pair: int):
    step = max(1, BLOCK // max(1, per_pair))
    for s in range(0, B, step):
        yield slice(s, min(B, s + step))


def mssd_set(R_e, t_e, R_g, t_g, pts, Rs, ts) -> np.ndarray:
    """``min_k max_x || (R_e x + t_e) - (R_g R_k x + R_g t_k + t_g) ||`` per pair.

    Parameters
    ----------
    R_e, t_e, R_g, t_g : (B, 3, 3), (B, 3)
        Estimate and ground truth (any 3x3, used as given), the points' units.
    pts : (N, 3) float
        Model vertices.
    Rs, ts : (K, 3, 3), (K, 3)
        The symmetry set (e.g. :func:`~u6d_bench.symmetry.formats.bop_symmetry_transformations`).

    Returns
    -------
    (B,) float
        In the units of ``pts``.
    """
    R_e, t_e, R_g, t_g, pts, Rs, ts = _check(R_e, t_e, R_g, t_g, pts, Rs, ts)
    out = np.empty(len(R_e))
    n_sym = len(Rs)
    for s in _blocks(len(R_e), n_sym * len(pts)):
        # (b, K, 3, 3) and (b, K, 3): the difference map x -> M x + c of each pair/element.
        M = R_e[s, None] - R_g[s, None] @ Rs[None]
        c = t_e[s, None] - np.einsum("bij,kj->bki", R_g[s], ts) - t_g[s, None]
        D = stacked_transform(pts, M.reshape(-1, 3, 3), c.reshape(-1, 3))  # (N, b K, 3)
        d = np.sqrt(np.einsum("nqi,nqi->nq", D, D)).max(axis=0)
        out[s] = d.reshape(-1, n_sym).min(axis=1)
    return out


def _projected(pts, P, p):
    """Pixel coordinates (N, q, 2) of ``P_q x + p_q`` (the camera matrix folded in)."""
    h = stacked_transform(pts, P, p)
    return h[..., :2] / h[..., 2:3]


def mspd_set(R_e, t_e, R_g, t_g, K, pts, Rs, ts) -> np.ndarray:
    """``min_k max_x || proj(K, R_e x + t_e) - proj(K, R_g R_k x + R_g t_k + t_g) ||``.

    Parameters
    ----------
    K : (3, 3) or (B, 3, 3) float
        Intrinsics, pixels.
    Other parameters as :func:`mssd_set`.

    Returns
    -------
    (B,) float
        Pixels.
    """
    R_e, t_e, R_g, t_g, pts, Rs, ts = _check(R_e, t_e, R_g, t_g, pts, Rs, ts)
    K = np.asarray(K, dtype=np.float64)
    K = np.broadcast_to(K, (len(R_e), 3, 3)) if K.shape == (3, 3) else K.reshape(-1, 3, 3)
    if len(K) != len(R_e) or not np.isfinite(K).all():
        raise U6DError(f"K must be a finite (3, 3) or ({len(R_e)}, 3, 3) array")
    out = np.empty(len(R_e))
    n_sym = len(Rs)
    for s in _blocks(len(R_e), n_sym * len(pts)):
        # K (R x + t) = (K R) x + K t: BOP's project_pts with P = K [R | t].
        Ks = K[s]
        pe = _projected(pts, Ks @ R_e[s], np.einsum("bij,bj->bi", Ks, t_e[s]))  # (N, b, 2)
        Rg = R_g[s, None] @ Rs[None]
        tg = np.einsum("bij,kj->bki", R_g[s], ts) + t_g[s, None]
        KRg = (Ks[:, None] @ Rg).reshape(-1, 3, 3)
        Ktg = np.einsum("bij,bkj->bki", Ks, tg).reshape(-1, 3)
        pg = _projected(pts, KRg, Ktg).reshape(len(pts), -1, n_sym, 2)
        diff = pg - pe[:, :, None]
        d = np.sqrt(np.einsum("nbki,nbki->nbk", diff, diff)).max(axis=0)
        out[s] = d.min(axis=1)
    return out
