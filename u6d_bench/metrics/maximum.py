"""BOP's maximum symmetry-aware distances: MSSD (metres) and MSPD (pixels).

``MSSD = min_{S} max_x || P_e x - P_g S x ||`` and
``MSPD = min_{S} max_x || proj(K, P_e x) - proj(K, P_g S x) ||``. Two modes:

``mode="bop"``
    Identical to the BOP toolkit (``pose_error.mssd`` / ``mspd`` over
    ``misc.get_symmetry_transformations(info, max_sym_disc_step=0.01)``): the set is
    ``spec.elements(bop_compat=True)``, i.e. each continuous axis sampled at
    ``ceil(pi / 0.01) = 315`` angles, the angle 0 included, combined with every discrete
    element. Sampling can only overestimate the continuous minimum.
``mode="exact"``
    The minimum over the whole continuous set. MSSD: exact (branch and bound over the axis
    angle, :mod:`u6d_bench.metrics.axis`; a sphere gives the centre distance, exact when
    the centre lies inside the points' convex hull). MSPD over a continuous axis: a 1
    degree scan refined by golden-section search around the three best samples (the
    projection is not a sinusoid, so this is a careful local search, not a certified
    global one); a sphere is not supported.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.metrics._common import check_poses, chunks
from u6d_bench.metrics.axis import axis_basis
from u6d_bench.metrics.distances import _sym_point_distances
from u6d_bench.metrics.iadd import _check_spec, axis_min, sphere_center_distance
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

_MODES = ("bop", "exact")
#: MSPD exact over an axis: scan resolution and golden-section iterations.
MSPD_SCAN = 360
MSPD_GOLDEN_ITERS = 60


def _check_mode(mode: str) -> str:
    if mode not in _MODES:
        raise U6DError(f"unknown mode {mode!r}", hint="use mode='bop' or mode='exact'.")
    return mode


def mssd(
    R_e, t_e, R_g, t_g, points, spec: SymmetrySpec, mode: str = "bop", max_sym_disc_step=0.01
) -> np.ndarray:
    """Maximum symmetry-aware surface distance (metres; lower is better).

    Parameters
    ----------
    R_e, t_e, R_g, t_g, points
        As :func:`~u6d_bench.metrics.add` (metres).
    spec : SymmetrySpec
    mode : "bop" or "exact"
        See the module docstring.
    max_sym_disc_step : float
        BOP's discretisation parameter (bop mode only).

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
    >>> from u6d_bench.metrics import mssd
    >>> from u6d_bench.symmetry import SymmetrySpec
    >>> tilt = rotation_about_axis(np.array([1.0, 0.0, 0.0]), 0.1)[None]
    >>> mssd(tilt, t_g, R_g, t_g, points, SymmetrySpec.none()).round(4)  # the worst point
    array([0.0071])
    """
    R_e, t_e, R_g, t_g, pts = check_poses(R_e, t_e, R_g, t_g, points)
    spec = _check_spec(spec)
    if _check_mode(mode) == "bop" or spec.case <= SymmetryCase.FINITE:
        Rs, ts = spec.elements(bop_compat=True, max_sym_disc_step=max_sym_disc_step)
        return _sym_point_distances(R_e, t_e, R_g, t_g, pts, Rs, ts, "max")
    if spec.case == SymmetryCase.AXIS:
        return axis_min(R_e, t_e, R_g, t_g, pts, spec, "max")
    _check_center_in_hull(pts, spec.sphere_center)
    return sphere_center_distance(R_e, t_e, R_g, t_g, spec.sphere_center)


def _check_center_in_hull(pts, center):
    from scipy.spatial import ConvexHull, QhullError

    try:
        eq = ConvexHull(pts).equations
    except (QhullError, ValueError):
        eq = None
    if eq is None or (eq[:, :3] @ center + eq[:, 3]).max() > 1e-12:
        raise U6DError(
            "exact MSSD of a sphere needs the sphere centre inside the evaluation points' "
            "convex hull (then it is the centre distance)",
            hint="check the sphere centre, or use mode='bop'.",
        )


def _project(K, X):
    """Pixel coordinates of camera-frame points X (..., N, 3) with K (..., 3, 3)."""
    p = np.einsum("...ij,...nj->...ni", K, X)
    return p[..., :2] / p[..., 2:3]


def _check_K(K, B: int) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape == (3, 3):
        K = np.broadcast_to(K, (B, 3, 3))
    if K.shape != (B, 3, 3) or not np.isfinite(K).all():
        raise U6DError(
            f"K must be a finite (3, 3) or ({B}, 3, 3) camera matrix, got shape {K.shape}",
            hint="pass the intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels.",
        )
    return K


def _mspd_set(R_e, t_e, R_g, t_g, K, pts, Rs, ts) -> np.ndarray:
    n_sym = len(Rs)
    out = np.empty(len(R_e))
    for s in chunks(len(R_e), len(pts), per_pair=2 * n_sym):
        Ks = K[s]
        pe = _project(Ks, np.einsum("bij,nj->bni", R_e[s], pts) + t_e[s][:, None])
        Rg = R_g[s][:, None] @ Rs[None]  # (b, S, 3, 3)
        tg = np.einsum("bij,sj->bsi", R_g[s], ts) + t_g[s][:, None]
        Xg = np.einsum("bsij,nj->bsni", Rg, pts) + tg[:, :, None]
        pg = _project(Ks[:, None], Xg)
        d = np.linalg.norm(pg - pe[:, None], axis=-1).max(axis=-1)
        out[s] = d.min(axis=1)
    return out


def _mspd_axis(R_e, t_e, R_g, t_g, K, pts, spec) -> np.ndarray:
    Q = axis_basis(spec.axis)
    p0 = spec.axis_point
    # Ground-truth side before the turn, in the axis basis: v = Q (D_k x + t_k - p0).
    V = np.einsum("ij,knj->kni", Q, np.einsum("kij,nj->kni", spec.R, pts) + spec.t[:, None] - p0)
    out = np.full(len(R_e), np.inf)
    step = 2.0 * np.pi / MSPD_SCAN
    block = 60
    for s in chunks(len(R_e), len(pts), per_pair=3 * block // 4):
        Ks = K[s]
        pe = _project(Ks, np.einsum("bij,nj->bni", R_e[s], pts) + t_e[s][:, None])
        E = R_g[s] @ Q.T  # columns: R_g e1, R_g e2, R_g a
        o = R_g[s] @ p0 + t_g[s]
        b = len(E)
        for k in range(len(V)):
            v1, v2, v3 = V[k][:, 0], V[k][:, 1], V[k][:, 2]
            # Camera-frame GT point at angle theta: P0 + cos(theta) Pc + sin(theta) Ps,
            # projected linearly by K before the division.
            P0 = o[:, None] + v3[None, :, None] * E[:, None, :, 2]
            Pc = v1[None, :, None] * E[:, None, :, 0] + v2[None, :, None] * E[:, None, :, 1]
            Ps = v1[None, :, None] * E[:, None, :, 1] - v2[None, :, None] * E[:, None, :, 0]
            h0, hc, hs = (np.einsum("bij,bnj->bni", Ks, P) for P in (P0, Pc, Ps))

            def f(theta, _h=(h0, hc, hs), _pe=pe):
                # theta (b, M) -> max pixel distance over the points, (b, M).
                c, sn = np.cos(theta)[..., None, None], np.sin(theta)[..., None, None]
                h = _h[0][:, None] + c * _h[1][:, None] + sn * _h[2][:, None]
                uv = h[..., :2] / h[..., 2:3]
                d = uv - _pe[:, None]
                return np.sqrt(np.einsum("bmni,bmni->bmn", d, d).max(axis=-1))

            grid = np.tile(step * np.arange(MSPD_SCAN), (b, 1))
            vals = np.concatenate(
                [f(grid[:, j : j + block]) for j in range(0, MSPD_SCAN, block)], axis=1
            )
            best3 = np.argsort(vals, axis=1)[:, :3]
            lo, hi = step * (best3 - 1.0), step * (best3 + 1.0)
            g = (np.sqrt(5.0) - 1.0) / 2.0
            x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
            f1, f2 = f(x1), f(x2)
            for _ in range(MSPD_GOLDEN_ITERS):
                left = f1 < f2  # the minimum is in [lo, x2]
                hi = np.where(left, x2, hi)
                lo = np.where(left, lo, x1)
                x_new = np.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
                f_new = f(x_new)
                x1, x2 = np.where(left, x_new, x2), np.where(left, x1, x_new)
                f1, f2 = np.where(left, f_new, f2), np.where(left, f1, f_new)
            refined = np.minimum(f1, f2).min(axis=1)
            out[s] = np.minimum(out[s], np.minimum(refined, vals.min(axis=1)))
    return out


def mspd(
    R_e,
    t_e,
    R_g,
    t_g,
    points,
    spec: SymmetrySpec,
    K,
    mode: str = "bop",
    max_sym_disc_step=0.01,
) -> np.ndarray:
    """Maximum symmetry-aware projection distance (pixels; lower is better).

    Parameters
    ----------
    R_e, t_e, R_g, t_g, points
        As :func:`~u6d_bench.metrics.add` (metres).
    spec : SymmetrySpec
    K : (3, 3) or (B, 3, 3) float
        Camera intrinsics, pixels. (BOP's threshold scales with the image width, the
        error itself does not need the image size.)
    mode : "bop" or "exact"
    max_sym_disc_step : float
        BOP's discretisation parameter (bop mode only).

    Returns
    -------
    (B,) float
        Pixels.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import mspd
    >>> from u6d_bench.symmetry import SymmetrySpec
    >>> K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    >>> mspd(R_g, t_g + [0.001, 0.0, 0.0], R_g, t_g, points, SymmetrySpec.none(), K).round(3)
    array([1.091])
    """
    R_e, t_e, R_g, t_g, pts = check_poses(R_e, t_e, R_g, t_g, points)
    spec = _check_spec(spec)
    K = _check_K(K, len(R_e))
    if _check_mode(mode) == "bop" or spec.case <= SymmetryCase.FINITE:
        Rs, ts = spec.elements(bop_compat=True, max_sym_disc_step=max_sym_disc_step)
        return _mspd_set(R_e, t_e, R_g, t_g, K, pts, Rs, ts)
    if spec.case == SymmetryCase.AXIS:
        return _mspd_axis(R_e, t_e, R_g, t_g, K, pts, spec)
    raise U6DError(
        "exact MSPD is not available for a spherical symmetry (the projected error has no "
        "closed-form minimum over all rotations)",
        hint="use mode='bop' (BOP's sampled set) for this object.",
    )
