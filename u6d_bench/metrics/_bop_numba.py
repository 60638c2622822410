"""Compiled MSSD / MSPD over a symmetry set (numba), branch and bound, the toolkit's order.

Imported only when :func:`u6d_bench.geometry.jit.use_numba` is true; the numpy code of
:mod:`u6d_bench.metrics.bop_errors` computes the same values.

Per pair, the minimum over the set of the maximum over the points. The elements are
visited nearest first (largest ``trace(R_e^T R_g S)``, i.e. smallest rotation angle from
the estimate), so the first complete maximum is already close to the minimum; the points
come in the caller's order (extremes first), and an element ends as soon as one point's
distance exceeds the best complete maximum. A point's distance only adds to the maximum,
so this never changes the result: it is the brute-force minimum, computed on fewer points.

Each distance is computed as the toolkit does, ``(R_e x + t_e) - (R_g S x + (R_g t_S +
t_g))`` (MSPD: both projected with ``K [R | t]``, divided by the third coordinate), so the
values agree with the toolkit's to a few ulps; the evaluator recomputes near-threshold
values in the toolkit's exact order (:mod:`u6d_bench.metrics.bop_toolkit_order`).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from u6d_bench.geometry.jit import njit_cached


@njit_cached(inline="always")
def _gt_elements(R_g, t_g, Rs, ts, R_e, G, g, score):  # pragma: no cover
    """G[k] = R_g Rs[k] (row-major), g[k] = R_g ts[k] + t_g, score[k] = -trace(R_e^T G_k)."""
    for k in range(Rs.shape[0]):
        s = 0.0
        for i in range(3):
            for j in range(3):
                v = R_g[i, 0] * Rs[k, 0, j] + R_g[i, 1] * Rs[k, 1, j] + R_g[i, 2] * Rs[k, 2, j]
                G[k, 3 * i + j] = v
                s += R_e[i, j] * v
            g[k, i] = (R_g[i, 0] * ts[k, 0] + R_g[i, 1] * ts[k, 1] + R_g[i, 2] * ts[k, 2]
                       + t_g[i])
        score[k] = -s


@njit_cached(parallel=True)
def mssd_bb(R_e, t_e, R_g, t_g, pts, Rs, ts, out):  # pragma: no cover
    """``out[b] = min_k max_i || (R_e x_i + t_e) - (G_k x_i + g_k) ||`` (units of pts).

    Parameters
    ----------
    R_e, t_e, R_g, t_g : (B, 3, 3), (B, 3), (B, 3, 3), (B, 3) float64
    pts : (N, 3) float64
        The candidate points (e.g. the hull's vertices), extremes first.
    Rs, ts : (K, 3, 3), (K, 3) float64
    out : (B,) float64
    """
    B, N, K = R_e.shape[0], pts.shape[0], Rs.shape[0]
    for b in prange(B):
        G = np.empty((K, 9))
        g = np.empty((K, 3))
        score = np.empty(K)
        _gt_elements(R_g[b], t_g[b], Rs, ts, R_e[b], G, g, score)
        order = np.argsort(score)
        pe = np.empty((N, 3))
        for i in range(N):
            x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
            for r in range(3):
                pe[i, r] = R_e[b, r, 0] * x0 + R_e[b, r, 1] * x1 + R_e[b, r, 2] * x2 + t_e[b, r]
        best = np.inf
        for kk in range(K):
            k = order[kk]
            worst = 0.0
            done = True
            for i in range(N):
                x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
                e0 = pe[i, 0] - (G[k, 0] * x0 + G[k, 1] * x1 + G[k, 2] * x2 + g[k, 0])
                e1 = pe[i, 1] - (G[k, 3] * x0 + G[k, 4] * x1 + G[k, 5] * x2 + g[k, 1])
                e2 = pe[i, 2] - (G[k, 6] * x0 + G[k, 7] * x1 + G[k, 8] * x2 + g[k, 2])
                d = e0 * e0 + e1 * e1 + e2 * e2
                if d > worst:
                    worst = d
                    if worst > best:
                        done = False
                        break
            if done and worst < best:
                best = worst
        out[b] = np.sqrt(best)


@njit_cached(parallel=True)
def mspd_bb(R_e, t_e, R_g, t_g, K_cam, pts, Rs, ts, out):  # pragma: no cover
    """``out[b] = min_k max_i || proj(K [R_e|t_e] x_i) - proj(K [G_k|g_k] x_i) ||`` (px).

    Parameters
    ----------
    K_cam : (B, 3, 3) float64
        Intrinsics per pair.
    Other parameters as :func:`mssd_bb` (every model vertex, extremes first).
    """
    B, N, K = R_e.shape[0], pts.shape[0], Rs.shape[0]
    for b in prange(B):
        G = np.empty((K, 9))
        g = np.empty((K, 3))
        score = np.empty(K)
        _gt_elements(R_g[b], t_g[b], Rs, ts, R_e[b], G, g, score)
        order = np.argsort(score)
        Kb = K_cam[b]
        # P_e = K [R_e | t_e]; the estimate's pixel coordinates once per pair.
        P = np.empty((3, 4))
        for r in range(3):
            for c in range(3):
                P[r, c] = (Kb[r, 0] * R_e[b, 0, c] + Kb[r, 1] * R_e[b, 1, c]
                           + Kb[r, 2] * R_e[b, 2, c])
            P[r, 3] = Kb[r, 0] * t_e[b, 0] + Kb[r, 1] * t_e[b, 1] + Kb[r, 2] * t_e[b, 2]
        uv = np.empty((N, 2))
        for i in range(N):
            x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
            h0 = P[0, 0] * x0 + P[0, 1] * x1 + P[0, 2] * x2 + P[0, 3]
            h1 = P[1, 0] * x0 + P[1, 1] * x1 + P[1, 2] * x2 + P[1, 3]
            h2 = P[2, 0] * x0 + P[2, 1] * x1 + P[2, 2] * x2 + P[2, 3]
            uv[i, 0] = h0 / h2
            uv[i, 1] = h1 / h2
        best = np.inf
        Q = np.empty((3, 4))
        for kk in range(K):
            k = order[kk]
            for r in range(3):
                for c in range(3):
                    Q[r, c] = Kb[r, 0] * G[k, c] + Kb[r, 1] * G[k, 3 + c] + Kb[r, 2] * G[k, 6 + c]
                Q[r, 3] = Kb[r, 0] * g[k, 0] + Kb[r, 1] * g[k, 1] + Kb[r, 2] * g[k, 2]
            worst = 0.0
            done = True
            for i in range(N):
                x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
                h2 = Q[2, 0] * x0 + Q[2, 1] * x1 + Q[2, 2] * x2 + Q[2, 3]
                du = uv[i, 0] - (Q[0, 0] * x0 + Q[0, 1] * x1 + Q[0, 2] * x2 + Q[0, 3]) / h2
                dv = uv[i, 1] - (Q[1, 0] * x0 + Q[1, 1] * x1 + Q[1, 2] * x2 + Q[1, 3]) / h2
                d = du * du + dv * dv
                if d > worst or d != d:
                    worst = d if d == d else np.inf
                    if worst > best:
                        done = False
                        break
            if done and worst < best:
                best = worst
        out[b] = np.sqrt(best)


@njit_cached(parallel=True)
def facet_margin_keep(pts, eq, tol, keep):  # pragma: no cover
    """``keep[i] |= max_f (eq[f, :3] . x_i + eq[f, 3]) >= tol`` for every point.

    A point stops at its first facet at or above ``tol`` (the points near or on the hull);
    the others, inside, visit every facet, without the (points x facets) matrix of numpy.

    Parameters
    ----------
    pts : (N, 3) float64
    eq : (F, 4) float64
        Qhull's facet equations (outward unit normal, offset).
    tol : float
        The margin (negative: inside by at most ``-tol`` counts).
    keep : (N,) bool
        Updated in place.
    """
    for i in prange(pts.shape[0]):
        if keep[i]:
            continue
        x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
        for f in range(eq.shape[0]):
            if eq[f, 0] * x0 + eq[f, 1] * x1 + eq[f, 2] * x2 + eq[f, 3] >= tol:
                keep[i] = True
                break
