"""Compiled Delaunay walks (numba): exact nearest model points of rigidly moved point sets.

Imported only when :func:`u6d_bench.geometry.jit.use_numba` is true. See
:mod:`u6d_bench.geometry.walk` for the graph and why the walks are exact.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from u6d_bench.geometry.jit import njit_cached


@njit_cached(inline="always")
def _walk(sites, ptr, nb, nbxyz, s, q0, q1, q2):  # pragma: no cover
    """Greedy walk from site ``s`` to the nearest site of its layer: (site, squared distance).

    A site with no strictly closer Delaunay neighbour is the layer's nearest site.
    """
    e0 = q0 - sites[s, 0]
    e1 = q1 - sites[s, 1]
    e2 = q2 - sites[s, 2]
    best = e0 * e0 + e1 * e1 + e2 * e2
    while True:
        jbest = -1
        for j in range(ptr[s], ptr[s + 1]):
            e0 = q0 - nbxyz[j, 0]
            e1 = q1 - nbxyz[j, 1]
            e2 = q2 - nbxyz[j, 2]
            dd = e0 * e0 + e1 * e1 + e2 * e2
            if dd < best:
                best = dd
                jbest = j
        if jbest < 0:
            return s, best
        s = nb[jbest]


@njit_cached(parallel=True)
def mean_nearest_distance(sites, ptr, nb, nbxyz, starts, brute, pts, A, c,
                          out):  # pragma: no cover
    """``out[b] = mean_i min_j || A_b pts_i + c_b - sites_j ||`` by greedy Delaunay walks.

    Parameters
    ----------
    sites : (S, 3) float64
        Distinct model points of the walked layers (metres).
    ptr, nb : (S+1,) int64, (E,) int32
        CSR adjacency of each layer's Delaunay graph (edges stay inside a layer).
    nbxyz : (E, 3) float64
        ``sites[nb]``: neighbour coordinates stored in adjacency order (contiguous reads).
    starts : (W,) int64
        Per layer, the site where each pose's first walk starts; later walks start at
        the previous query's nearest site of that layer (queries come in a spatially
        coherent order).
    brute : (M, 3) float64
        Further model points compared with every query (often none).
    pts : (N, 3) float64
        Points to move and query.
    A, c : (B, 3, 3), (B, 3) float64
        Rigid maps into the sites' frame.
    out : (B,) float64
        Written with the mean nearest distances (metres).
    """
    B = A.shape[0]
    N = pts.shape[0]
    W = starts.shape[0]
    M = brute.shape[0]
    for b in prange(B):
        a00, a01, a02 = A[b, 0, 0], A[b, 0, 1], A[b, 0, 2]
        a10, a11, a12 = A[b, 1, 0], A[b, 1, 1], A[b, 1, 2]
        a20, a21, a22 = A[b, 2, 0], A[b, 2, 1], A[b, 2, 2]
        c0, c1, c2 = c[b, 0], c[b, 1], c[b, 2]
        cur = starts.copy()
        total = 0.0
        for i in range(N):
            x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
            q0 = a00 * x0 + a01 * x1 + a02 * x2 + c0
            q1 = a10 * x0 + a11 * x1 + a12 * x2 + c1
            q2 = a20 * x0 + a21 * x1 + a22 * x2 + c2
            nearest = np.inf
            for w in range(W):
                s, best = _walk(sites, ptr, nb, nbxyz, cur[w], q0, q1, q2)
                cur[w] = s
                if best < nearest:
                    nearest = best
            for m in range(M):
                e0 = q0 - brute[m, 0]
                e1 = q1 - brute[m, 1]
                e2 = q2 - brute[m, 2]
                dd = e0 * e0 + e1 * e1 + e2 * e2
                if dd < nearest:
                    nearest = dd
            total += np.sqrt(nearest)
        out[b] = total / N


@njit_cached(parallel=True)
def mean_nearest_distance_one_layer(sites, ptr, nb, nbxyz, start, pts, A, c,
                                    out):  # pragma: no cover
    """:func:`mean_nearest_distance` for the usual graph: one layer, no brute-force points.

    ``start`` is that layer's first site (an int); no per-pose bookkeeping.
    """
    B = A.shape[0]
    N = pts.shape[0]
    for b in prange(B):
        a00, a01, a02 = A[b, 0, 0], A[b, 0, 1], A[b, 0, 2]
        a10, a11, a12 = A[b, 1, 0], A[b, 1, 1], A[b, 1, 2]
        a20, a21, a22 = A[b, 2, 0], A[b, 2, 1], A[b, 2, 2]
        c0, c1, c2 = c[b, 0], c[b, 1], c[b, 2]
        cur = start
        total = 0.0
        for i in range(N):
            x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
            q0 = a00 * x0 + a01 * x1 + a02 * x2 + c0
            q1 = a10 * x0 + a11 * x1 + a12 * x2 + c1
            q2 = a20 * x0 + a21 * x1 + a22 * x2 + c2
            cur, best = _walk(sites, ptr, nb, nbxyz, cur, q0, q1, q2)
            total += np.sqrt(best)
        out[b] = total / N
