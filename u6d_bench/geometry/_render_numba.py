"""Compiled z-buffer rasteriser (numba) for :mod:`u6d_bench.geometry.render`.

Imported only when :func:`u6d_bench.geometry.jit.use_numba` is true (or ``fast=True``).
"""

from __future__ import annotations

import math

from u6d_bench.geometry.jit import njit_cached


@njit_cached()
def raster_depth(u, v, z, F, far_m, eps, out):  # pragma: no cover - compiled
    """Nearest camera z per pixel of ``out`` (h, w), 0 where no triangle covers it.

    Parameters
    ----------
    u, v, z : (V,) float64
        Window coordinates of the vertices (pixel ``(x, y)`` samples ``(x, y)``) and their
        camera z (metres).
    F : (T, 3) int64
        Triangles whose vertices are all in front of the near plane.
    far_m : float
        Fragments beyond this z are dropped.
    eps : float
        Barycentric tolerance (as the numpy path).
    out : (h, w) float64
        Zeroed; written in place.
    """
    h, w = out.shape
    for t in range(F.shape[0]):
        i0, i1, i2 = F[t, 0], F[t, 1], F[t, 2]
        u0, u1, u2 = u[i0], u[i1], u[i2]
        v0, v1, v2 = v[i0], v[i1], v[i2]
        area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
        if abs(area) <= 1e-14:
            continue
        x0 = max(math.ceil(min(u0, u1, u2) - 1e-7), 0)
        x1 = min(math.floor(max(u0, u1, u2) + 1e-7), w - 1)
        y0 = max(math.ceil(min(v0, v1, v2) - 1e-7), 0)
        y1 = min(math.floor(max(v0, v1, v2) + 1e-7), h - 1)
        if x1 < x0 or y1 < y0:
            continue
        A0 = (v1 - v2) / area
        B0 = (u2 - u1) / area
        C0 = (u1 * v2 - u2 * v1) / area
        A1 = (v2 - v0) / area
        B1 = (u0 - u2) / area
        C1 = (u2 * v0 - u0 * v2) / area
        A2 = -A0 - A1
        B2 = -B0 - B1
        C2 = 1.0 - C0 - C1
        iz0, iz1, iz2 = 1.0 / z[i0], 1.0 / z[i1], 1.0 / z[i2]
        Az = A0 * iz0 + A1 * iz1 + A2 * iz2
        Bz = B0 * iz0 + B1 * iz1 + B2 * iz2
        Cz = C0 * iz0 + C1 * iz1 + C2 * iz2
        for py in range(y0, y1 + 1):
            y = float(py)
            for px in range(x0, x1 + 1):
                x = float(px)
                if A0 * x + B0 * y + C0 < -eps:
                    continue
                if A1 * x + B1 * y + C1 < -eps:
                    continue
                if A2 * x + B2 * y + C2 < -eps:
                    continue
                zf = 1.0 / (Az * x + Bz * y + Cz)
                if zf <= 0.0 or zf > far_m:
                    continue
                d = out[py, px]
                if d == 0.0 or zf < d:
                    out[py, px] = zf
