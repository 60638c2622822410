"""Compiled point-distance kernels (numba) for ADD, ACPD, MCPD and IADD's finite case.

Imported only when :func:`u6d_bench.geometry.jit.use_numba` is true; the numpy
implementation in :mod:`u6d_bench.metrics.distances` computes the same values.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from u6d_bench.geometry.jit import njit_cached


@njit_cached(parallel=True)
def min_reduced_distance(A, c, Rs, ts, pts, use_max, out):  # pragma: no cover
    """``out[b] = min_k reduce_i || (A_b - Rs_k) x_i + (c_b - ts_k) ||`` (metres).

    ``reduce`` is the mean (``use_max`` false) or the maximum over the points. An element
    is abandoned as soon as its partial sum (or maximum) cannot beat the best one so far:
    every term is non-negative, so this never changes the minimum.

    Parameters
    ----------
    A, c : (B, 3, 3), (B, 3) float64
        Per-pose linear part and offset.
    Rs, ts : (K, 3, 3), (K, 3) float64
        Elements subtracted from every pose.
    pts : (N, 3) float64
        Points, metres.
    use_max : bool
    out : (B,) float64
        Written with the result.
    """
    B = A.shape[0]
    K = Rs.shape[0]
    N = pts.shape[0]
    for b in prange(B):
        best = np.inf
        for k in range(K):
            m00 = A[b, 0, 0] - Rs[k, 0, 0]
            m01 = A[b, 0, 1] - Rs[k, 0, 1]
            m02 = A[b, 0, 2] - Rs[k, 0, 2]
            m10 = A[b, 1, 0] - Rs[k, 1, 0]
            m11 = A[b, 1, 1] - Rs[k, 1, 1]
            m12 = A[b, 1, 2] - Rs[k, 1, 2]
            m20 = A[b, 2, 0] - Rs[k, 2, 0]
            m21 = A[b, 2, 1] - Rs[k, 2, 1]
            m22 = A[b, 2, 2] - Rs[k, 2, 2]
            d0 = c[b, 0] - ts[k, 0]
            d1 = c[b, 1] - ts[k, 1]
            d2 = c[b, 2] - ts[k, 2]
            # Sum (or max) in blocks of 64 points, checked against the best between blocks.
            bound = best * N if not use_max else best
            acc = 0.0
            i = 0
            while i < N:
                stop = min(N, i + 64)
                for j in range(i, stop):
                    x0, x1, x2 = pts[j, 0], pts[j, 1], pts[j, 2]
                    e0 = m00 * x0 + m01 * x1 + m02 * x2 + d0
                    e1 = m10 * x0 + m11 * x1 + m12 * x2 + d1
                    e2 = m20 * x0 + m21 * x1 + m22 * x2 + d2
                    dist = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                    if use_max:
                        acc = max(acc, dist)
                    else:
                        acc += dist
                i = stop
                if acc >= bound:
                    break
            if i >= N and acc < bound:
                best = acc if use_max else acc / N
        out[b] = best
