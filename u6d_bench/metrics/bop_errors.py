"""MSSD and MSPD as the BOP toolkit computes them: any 3x3 matrices, an explicit set.

The toolkit's ``pose_error.mssd`` / ``mspd`` transform the model's vertices by the
estimate and by the ground truth composed with each symmetry, in the camera frame, and
take the minimum over the set of the maximum distance. They never check that a matrix
is a rotation: BOP's own GT rotations are rounded (LM-O's are off orthonormality by up to
9.4e-3) and the toolkit uses them as stored. These functions do the same, in the
toolkit's order of operations, so that the BOP modes of :mod:`u6d_bench.evaluation.bop`
agree with the toolkit to a few ulps; the evaluator recomputes every value near a
decision in the toolkit's exact order (:mod:`u6d_bench.metrics.bop_toolkit_order`), so
that every decision is the toolkit's. (:func:`u6d_bench.metrics.mssd` works in the ground
truth's model frame, which assumes proper rotations; the two agree to rounding when they
are.)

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


def extremes_first(pts: np.ndarray) -> np.ndarray:
    """The points ordered by decreasing distance from their centroid (a stable order).

    The branch and bound of the kernels ends an element at its first point beyond the best
    maximum: the far points are the likeliest to be that point.
    """
    r = np.einsum("ni,ni->n", pts - pts.mean(axis=0), pts - pts.mean(axis=0))
    return pts[np.argsort(-r, kind="stable")]


def hull_candidates(pts: np.ndarray) -> np.ndarray:
    """The points where ``max_x || A x + b ||`` can be attained, for any A, b: extremes first.

    ``x -> || A x + b ||`` is convex, so over a finite set its maximum is attained at a
    vertex of the set's convex hull (every other point is a convex combination of those).
    Kept: the hull's vertices, and every point that Qhull's facets do not place inside by
    more than ``1e-9`` of the points' extent (Qhull merges nearly coplanar facets, which
    could drop a vertex by a rounding margin). Flat, collinear or repeated sets (no 3-D
    hull) keep every distinct point.

    The answer depends only on the points' values: it is computed once per distinct set
    in a process (an evaluation asks for each object's once per protocol), and a copy is
    returned.

    Parameters
    ----------
    pts : (N, 3) float
        Model vertices.

    Returns
    -------
    (M, 3) float
        M <= N distinct points, ordered by :func:`extremes_first`.
    """
    import hashlib

    pts = np.ascontiguousarray(pts, dtype=np.float64)
    key = (pts.shape, hashlib.blake2b(pts.tobytes(), digest_size=16).digest())
    hit = _HULLS.get(key)
    if hit is None:
        hit = _hull_candidates(pts)
        if len(_HULLS) >= _HULLS_MAX:
            _HULLS.pop(next(iter(_HULLS)))
        _HULLS[key] = hit
    return hit.copy()


#: hull_candidates' memo: (shape, digest of the points) -> candidates; a few hundred
#: models at most in one process.
_HULLS: dict[tuple, np.ndarray] = {}
_HULLS_MAX = 512


def _hull_candidates(pts: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull, QhullError

    uniq = np.unique(pts, axis=0)
    if len(uniq) > 8:
        try:
            hull = ConvexHull(uniq)
        except (QhullError, ValueError):
            hull = None
        if hull is not None:
            eq = np.ascontiguousarray(hull.equations, dtype=np.float64)
            extent = float(np.abs(uniq - uniq.mean(axis=0)).max()) or 1.0
            keep = np.zeros(len(uniq), bool)
            keep[hull.vertices] = True
            # Which points of a borderline margin are kept only adds candidates beyond the
            # hull's vertices (where the maxima are): the two paths may differ there by an
            # ulp of a facet distance, never in a maximum.
            kern = _kernel(len(uniq) * len(eq))
            if kern is not None:
                from u6d_bench.geometry.jit import KERNEL_LOCK

                with KERNEL_LOCK:
                    kern.facet_margin_keep(uniq, eq, -1e-9 * extent, keep)
            else:
                # blocks of 256 points: the (points x facets) distances stay in cache
                for s in range(0, len(uniq), 256):
                    d = uniq[s:s + 256] @ eq[:, :3].T + eq[:, 3]
                    keep[s:s + 256] |= d.max(axis=1) >= -1e-9 * extent
            uniq = uniq[keep]
    return extremes_first(uniq)


def _kernel(work: int):
    from u6d_bench.geometry.jit import use_numba

    if not use_numba(work):
        return None
    from u6d_bench.metrics import _bop_numba

    return _bop_numba


def _gt_sets(R_g, t_g, Rs, ts):
    """``R_g R_k`` (b, K, 3, 3) and ``R_g t_k + t_g`` (b, K, 3): the toolkit's GT side."""
    return R_g[:, None] @ Rs[None], np.einsum("bij,kj->bki", R_g, ts) + t_g[:, None]


def mssd_set(R_e, t_e, R_g, t_g, pts, Rs, ts, *, candidates=None) -> np.ndarray:
    """``min_k max_x || (R_e x + t_e) - (R_g R_k x + (R_g t_k + t_g)) ||`` per pair.

    Computed in that order (the toolkit's) over the hull's vertices
    (:func:`hull_candidates`, where the maximum is attained), with the compiled branch and
    bound (:mod:`u6d_bench.metrics._bop_numba`) where numba is there and the call is
    large, else vectorised numpy: the same values to a few ulps, the brute force's.

    Parameters
    ----------
    R_e, t_e, R_g, t_g : (B, 3, 3), (B, 3)
        Estimate and ground truth (any 3x3, used as given), the points' units.
    pts : (N, 3) float
        Model vertices.
    Rs, ts : (K, 3, 3), (K, 3)
        The symmetry set (e.g. :func:`~u6d_bench.symmetry.formats.bop_symmetry_transformations`).
    candidates : (M, 3) float, optional
        ``hull_candidates(pts)``, when the caller has it already.

    Returns
    -------
    (B,) float
        In the units of ``pts``.
    """
    R_e, t_e, R_g, t_g, pts, Rs, ts = _check(R_e, t_e, R_g, t_g, pts, Rs, ts)
    pts = hull_candidates(pts) if candidates is None else np.asarray(candidates, np.float64)
    out = np.empty(len(R_e))
    n_sym = len(Rs)
    kern = _kernel(len(R_e) * n_sym * len(pts))
    if kern is not None and len(R_e):
        from u6d_bench.geometry.jit import KERNEL_LOCK

        with KERNEL_LOCK:
            kern.mssd_bb(R_e, t_e, R_g, t_g, pts, Rs, ts, out)
        return out
    for s in _blocks(len(R_e), n_sym * len(pts)):
        pe = stacked_transform(pts, R_e[s], t_e[s])  # (N, b, 3)
        G, g = _gt_sets(R_g[s], t_g[s], Rs, ts)
        pg = stacked_transform(pts, G.reshape(-1, 3, 3), g.reshape(-1, 3))  # (N, b K, 3)
        D = pe.repeat(n_sym, axis=1) - pg
        d = np.sqrt(np.einsum("nqi,nqi->nq", D, D)).max(axis=0)
        out[s] = d.reshape(-1, n_sym).min(axis=1)
    return out


def _projected(pts, P, p):
    """Pixel coordinates (N, q, 2) of ``P_q x + p_q`` (the camera matrix folded in)."""
    h = stacked_transform(pts, P, p)
    with np.errstate(divide="ignore", invalid="ignore"):  # a vertex on the camera plane
        return h[..., :2] / h[..., 2:3]


def mspd_set(R_e, t_e, R_g, t_g, K, pts, Rs, ts) -> np.ndarray:
    """``min_k max_x || proj(K, R_e x + t_e) - proj(K, R_g R_k x + R_g t_k + t_g) ||``.

    Projections as the toolkit's ``project_pts`` (``K [R | t]`` applied to ``[x; 1]``,
    divided by the third coordinate); compiled branch and bound or vectorised numpy as
    :func:`mssd_set`, over every vertex (the projection is not convex).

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
    kern = _kernel(len(R_e) * n_sym * len(pts))
    if kern is not None and len(R_e):
        from u6d_bench.geometry.jit import KERNEL_LOCK

        with KERNEL_LOCK:
            kern.mspd_bb(R_e, t_e, R_g, t_g, np.ascontiguousarray(K), extremes_first(pts),
                         Rs, ts, out)
        return out
    for s in _blocks(len(R_e), n_sym * len(pts)):
        # K (R x + t) = (K R) x + K t: BOP's project_pts with P = K [R | t].
        Ks = K[s]
        pe = _projected(pts, Ks @ R_e[s], np.einsum("bij,bj->bi", Ks, t_e[s]))  # (N, b, 2)
        G, g = _gt_sets(R_g[s], t_g[s], Rs, ts)
        KRg = (Ks[:, None] @ G).reshape(-1, 3, 3)
        Ktg = np.einsum("bij,bkj->bki", Ks, g).reshape(-1, 3)
        pg = _projected(pts, KRg, Ktg).reshape(len(pts), -1, n_sym, 2)
        diff = pg - pe[:, :, None]
        d = np.sqrt(np.einsum("nbki,nbki->nbk", diff, diff)).max(axis=0)
        d = np.where(np.isnan(d), np.inf, d)
        out[s] = d.min(axis=1)
    return out
