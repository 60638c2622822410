"""Compiled Delaunay walks (numba): exact nearest model points of rigidly moved point sets.

Imported only when :func:`u6d_bench.geometry.jit.use_numba` is true. See
:meth:`u6d_bench.geometry.kdtree.ModelIndex.mean_nearest_distance` for the method.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from u6d_bench.geometry.jit import njit_cached


@njit_cached(parallel=True)
def mean_nearest_distance(sites, ptr, nb, nbxyz, start, pts, A, c, out):  # pragma: no cover
    """``out[b] = mean_i min_j || A_b pts_i + c_b - sites_j ||`` by greedy Delaunay walks.

    Parameters
    ----------
    sites : (S, 3) float64
        Distinct model points (metres).
    ptr, nb : (S+1,) int64, (E,) int32
        CSR adjacency of the sites' Delaunay graph (plus extra edges; extra edges never
        change the result).
    nbxyz : (E, 3) float64
        ``sites[nb]``: neighbour coordinates stored in adjacency order (contiguous reads).
    start : int
        Site where each pose's first walk starts; later walks start at the previous
        query's nearest site (queries come in a spatially coherent order).
    pts : (N, 3) float64
        Points to move and query.
    A, c : (B, 3, 3), (B, 3) float64
        Rigid maps into the sites' frame.
    out : (B,) float64
        Written with the mean nearest distances (metres).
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
            e0 = q0 - sites[cur, 0]
            e1 = q1 - sites[cur, 1]
            e2 = q2 - sites[cur, 2]
            best = e0 * e0 + e1 * e1 + e2 * e2
            # A site with no strictly closer Delaunay neighbour is the nearest site.
            while True:
                jbest = -1
                for j in range(ptr[cur], ptr[cur + 1]):
                    e0 = q0 - nbxyz[j, 0]
                    e1 = q1 - nbxyz[j, 1]
                    e2 = q2 - nbxyz[j, 2]
                    dd = e0 * e0 + e1 * e1 + e2 * e2
                    if dd < best:
                        best = dd
                        jbest = j
                if jbest < 0:
                    break
                cur = nb[jbest]
            total += np.sqrt(best)
        out[b] = total / N

