"""CPU depth rendering of a triangle mesh with the BOP toolkit's conventions (no OpenGL).

VSD (:mod:`u6d_bench.metrics.vsd`) compares depth images of the object model rendered in
two poses. The BOP toolkit renders them with OpenGL (vispy on Mesa); this module gives
the same depth images on the CPU:

- pinhole camera ``K`` (OpenCV frame: x right, y down, z forward), image ``width x height``;
- pixel ``(x, y)`` shows the surface at the image point ``(x + 0.5, y + 0.5)``
  (``pixel_offset``): OpenGL samples a pixel at its centre in window coordinates, and
  the toolkit's projection matrix maps the image point ``K [X/Z, Y/Z, 1]`` to window
  coordinates unchanged, so its pixel ``x`` shows ``u = x + 0.5``;
- depth = the camera z of the nearest surface along that ray (both faces drawn: the
  toolkit does not cull back faces), 0 where no triangle covers the pixel;
- near/far clipping: a fragment beyond ``far_m`` is dropped; a triangle with a vertex
  nearer than ``near_m`` is dropped whole (OpenGL would clip it to its visible part; the
  toolkit puts its near plane at the model's bounding box, so this only differs for a
  model that reaches behind ``near_m``).

Three implementations compute the same image: a compiled scan-line kernel (numba, the
``fast`` extra; :mod:`u6d_bench.geometry.jit` picks it), a vectorised numpy rasteriser
(every triangle's pixel box expanded into candidate fragments, resolved with one
``np.minimum.at``), and :func:`render_depth_exact`, a brute-force ray caster (every
pixel ray against every triangle, Moller-Trumbore in 3D) that the tests compare them
with. Depth at a covered pixel is exact to floating-point rounding; the implementations
differ only for pixel centres within ~1e-9 px of a silhouette edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from u6d_bench.errors import U6DError

#: Where a pixel samples the image plane, in pixels (OpenGL's pixel-centre rule).
PIXEL_OFFSET = 0.5
#: Triangles with a vertex nearer than this (metres) are not drawn.
NEAR_M = 1e-3
#: Tolerance on barycentric coordinates: a pixel centre on an edge shared by two
#: triangles is covered by both (no cracks); the z-test resolves the overlap.
EPS = 1e-9
#: Candidate fragments per numpy batch (bounds memory: ~100 bytes each).
CHUNK = 1_000_000


@dataclass(frozen=True)
class Window:
    """A pixel rectangle of the image: columns ``x0 .. x0+width-1``, rows ``y0 ..``."""

    x0: int
    y0: int
    width: int
    height: int

    @property
    def slices(self) -> tuple[slice, slice]:
        """(rows, columns) slices of a full image."""
        return slice(self.y0, self.y0 + self.height), slice(self.x0, self.x0 + self.width)


def camera_vertices(vertices_m: np.ndarray, R: np.ndarray, t_m: np.ndarray) -> np.ndarray:
    """(V, 3) vertices in the camera frame, ``R X + t`` (metres)."""
    V = np.asarray(vertices_m, dtype=np.float64)
    return V @ np.asarray(R, dtype=np.float64).T + np.asarray(t_m, dtype=np.float64).reshape(3)


def _check(vertices, faces, K, width, height):
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise U6DError(f"vertices must be (V, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and not np.issubdtype(F.dtype, np.integer)):
        raise U6DError(f"faces must be (F, 3) integer vertex indices, got {F.shape} {F.dtype}")
    F = F.astype(np.int64)
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise U6DError(f"faces index vertices outside 0..{len(V) - 1}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise U6DError(f"K must be a finite (3, 3) intrinsic matrix with fx, fy > 0, got {K}")
    if int(width) < 1 or int(height) < 1:
        raise U6DError(f"image size must be positive, got {width}x{height}")
    if not np.isfinite(V).all():
        raise U6DError("vertices contain NaN or inf")
    return V, F, K


def screen_coords(
    V_cam: np.ndarray, K: np.ndarray, pixel_offset: float = PIXEL_OFFSET
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image coordinates of camera-frame vertices, shifted so that pixel ``(x, y)``
    samples ``(x, y)``: ``(u, v, z)``, each (V,)."""
    z = V_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * V_cam[:, 0] / z + (K[0, 2] - pixel_offset)
        v = K[1, 1] * V_cam[:, 1] / z + (K[1, 2] - pixel_offset)
    return u, v, z


def screen_box(u, v, z, width: int, height: int, near_m: float = NEAR_M) -> Window | None:
    """The smallest window holding every pixel the vertices in front of ``near_m`` can
    cover (None when it misses the image)."""
    front = z >= near_m
    if not front.any():
        return None
    uf, vf = u[front], v[front]
    x0 = max(int(np.floor(uf.min())), 0)
    x1 = min(int(np.ceil(uf.max())), int(width) - 1)
    y0 = max(int(np.floor(vf.min())), 0)
    y1 = min(int(np.ceil(vf.max())), int(height) - 1)
    if x1 < x0 or y1 < y0:
        return None
    return Window(x0, y0, x1 - x0 + 1, y1 - y0 + 1)


def project_box(V_cam: np.ndarray, K: np.ndarray, width: int, height: int,
                pixel_offset: float = PIXEL_OFFSET, near_m: float = NEAR_M) -> Window | None:
    """:func:`screen_box` of camera-frame vertices."""
    return screen_box(*screen_coords(V_cam, K, pixel_offset), width, height, near_m)


def _screen(V_cam, F, K, window, pixel_offset, near_m):
    """Per-vertex window coordinates; the faces that can be drawn (all vertices in front)."""
    u, v, z = screen_coords(V_cam, K, pixel_offset)
    return _faces_in_front(u - window.x0, v - window.y0, z, F, near_m)


def _faces_in_front(u, v, z, F, near_m):
    front = z >= near_m
    if front.all():  # the usual case, the whole object in front: no per-face gather
        return u, v, z, F
    return u, v, z, F[front[F].all(axis=1)]


def _raster_numpy(u, v, z, F, w, h, far_m):
    """Vectorised z-buffer; returns (h, w) depth (0 = nothing)."""
    depth = np.full(w * h, np.inf)
    if len(F) == 0:
        return np.zeros((h, w))
    tu, tv, tz = u[F], v[F], z[F]
    area = (tu[:, 1] - tu[:, 0]) * (tv[:, 2] - tv[:, 0]) - (tu[:, 2] - tu[:, 0]) * (
        tv[:, 1] - tv[:, 0])
    x0 = np.maximum(np.ceil(tu.min(1) - 1e-7), 0)
    x1 = np.minimum(np.floor(tu.max(1) + 1e-7), w - 1)
    y0 = np.maximum(np.ceil(tv.min(1) - 1e-7), 0)
    y1 = np.minimum(np.floor(tv.max(1) + 1e-7), h - 1)
    ok = (np.abs(area) > 1e-14) & (x1 >= x0) & (y1 >= y0)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return np.zeros((h, w))
    tu, tv, tz, area = tu[idx], tv[idx], tz[idx], area[idx]
    u0, u1, u2 = tu.T
    v0, v1, v2 = tv.T
    # Barycentrics as affine functions of the pixel: b_i = A_i x + B_i y + C_i.
    A0, B0, C0 = (v1 - v2) / area, (u2 - u1) / area, (u1 * v2 - u2 * v1) / area
    A1, B1, C1 = (v2 - v0) / area, (u0 - u2) / area, (u2 * v0 - u0 * v2) / area
    A2, B2, C2 = -A0 - A1, -B0 - B1, 1.0 - C0 - C1
    iz = 1.0 / tz
    coef = np.column_stack([A0, B0, C0, A1, B1, C1, A2, B2, C2,
                            A0 * iz[:, 0] + A1 * iz[:, 1] + A2 * iz[:, 2],
                            B0 * iz[:, 0] + B1 * iz[:, 1] + B2 * iz[:, 2],
                            C0 * iz[:, 0] + C1 * iz[:, 1] + C2 * iz[:, 2]])
    bx0, by0 = x0[idx].astype(np.int64), y0[idx].astype(np.int64)
    bw = x1[idx].astype(np.int64) - bx0 + 1
    counts = bw * (y1[idx].astype(np.int64) - by0 + 1)
    ends = np.cumsum(counts)
    start = 0
    while start < len(counts):
        base = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, base + CHUNK, side="right")), start + 1)
        c = counts[start:stop]
        tri = np.repeat(np.arange(start, stop), c)
        off = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        px = bx0[tri] + off % bw[tri]
        py = by0[tri] + off // bw[tri]
        k = coef[tri]
        x, y = px.astype(np.float64), py.astype(np.float64)
        inside = ((k[:, 0] * x + k[:, 1] * y + k[:, 2] >= -EPS)
                  & (k[:, 3] * x + k[:, 4] * y + k[:, 5] >= -EPS)
                  & (k[:, 6] * x + k[:, 7] * y + k[:, 8] >= -EPS))
        k, x, y = k[inside], x[inside], y[inside]
        zf = 1.0 / (k[:, 9] * x + k[:, 10] * y + k[:, 11])
        pix = (py * w + px)[inside]
        keep = (zf > 0) & (zf <= far_m)
        np.minimum.at(depth, pix[keep], zf[keep])
        start = stop
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(h, w)


def render_depth(
    vertices_m: np.ndarray,
    faces: np.ndarray,
    R: np.ndarray,
    t_m: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    *,
    window: Window | None = None,
    near_m: float = NEAR_M,
    far_m: float = np.inf,
    pixel_offset: float = PIXEL_OFFSET,
    fast: bool | None = None,
) -> np.ndarray:
    """Depth image of a mesh in pose ``(R, t)``.

    Parameters
    ----------
    vertices_m : (V, 3) float
        Model vertices, metres (model frame).
    faces : (F, 3) int
        Triangles as vertex indices (either winding: both faces are drawn).
    R, t_m : (3, 3), (3,)
        Model -> camera pose, metres.
    K : (3, 3)
        Intrinsics, pixels.
    width, height : int
        Image size, pixels.
    window : Window, optional
        Render only this rectangle of the image (the result has the window's shape).
    near_m, far_m : float
        Clipping distances (camera z, metres), see the module docstring.
    pixel_offset : float
        Image point sampled by pixel ``(x, y)``: ``(x + offset, y + offset)``.
    fast : bool, optional
        True: the compiled kernel (numba); False: numpy; None: as
        :func:`u6d_bench.geometry.jit.use_numba` decides for this mesh's size.

    Returns
    -------
    (H, W) float64
        Camera-z depth, metres; 0 where no surface.
    """
    V, F, K = _check(vertices_m, faces, K, width, height)
    V_cam = camera_vertices(V, R, t_m)
    return render_depth_cam(V_cam, F, K, width, height, window=window, near_m=near_m,
                            far_m=far_m, pixel_offset=pixel_offset, fast=fast)


def render_depth_cam(V_cam, F, K, width, height, *, window=None, near_m=NEAR_M, far_m=np.inf,
                     pixel_offset=PIXEL_OFFSET, fast=None) -> np.ndarray:
    """:func:`render_depth` of vertices already in the camera frame (checked inputs)."""
    u, v, z = screen_coords(V_cam, K, pixel_offset)
    return render_depth_screen(u, v, z, F, width, height, window=window, near_m=near_m,
                               far_m=far_m, fast=fast)


def render_depth_screen(u, v, z, F, width, height, *, window=None, near_m=NEAR_M,
                        far_m=np.inf, fast=None) -> np.ndarray:
    """:func:`render_depth` from :func:`screen_coords` (projection done once by callers
    that also need :func:`screen_box`)."""
    if window is None:
        window = Window(0, 0, int(width), int(height))
    u, v, z, Fd = _faces_in_front(u - window.x0, v - window.y0, z, F, near_m)
    if fast is None:
        from u6d_bench.geometry.jit import use_numba

        fast = use_numba(None)
    if fast:
        from u6d_bench.geometry._render_numba import raster_depth

        out = np.zeros((window.height, window.width))
        raster_depth(u, v, z, Fd, float(far_m), EPS, out)
        return out
    return _raster_numpy(u, v, z, Fd, window.width, window.height, float(far_m))


def render_depth_exact(vertices_m, faces, R, t_m, K, width, height, *, near_m=NEAR_M,
                       far_m=np.inf, pixel_offset=PIXEL_OFFSET) -> np.ndarray:
    """The reference: every pixel ray against every triangle in 3D (slow; for tests).

    Same parameters and result as :func:`render_depth` (no window).
    """
    V, F, K = _check(vertices_m, faces, K, width, height)
    V_cam = camera_vertices(V, R, t_m)
    W, H = int(width), int(height)
    xs, ys = np.meshgrid(np.arange(W) + pixel_offset, np.arange(H) + pixel_offset)
    d = np.stack([(xs - K[0, 2]) / K[0, 0], (ys - K[1, 2]) / K[1, 1], np.ones_like(xs)], -1)
    d = d.reshape(-1, 3)
    best = np.full(len(d), np.inf)
    for a, b, c in V_cam[F]:
        if min(a[2], b[2], c[2]) < near_m:
            continue
        e1, e2 = b - a, c - a
        p = np.cross(d, e2)
        det = p @ e1
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = -a  # ray origin is the camera centre
            bu = (p @ s) * inv
            q = np.cross(s, e1)
            bv = (d @ q) * inv
            tz = (q @ e2) * inv  # ray parameter = camera z (d has z = 1)
        hit = ((np.abs(det) > 1e-300) & (bu >= -EPS) & (bv >= -EPS) & (bu + bv <= 1 + EPS)
               & (tz > 0) & (tz <= far_m))
        best = np.where(hit & (tz < best), tz, best)
    best[~np.isfinite(best)] = 0.0
    return best.reshape(H, W)


def depth_to_distance(depth_m: np.ndarray, K: np.ndarray,
                      window: Window | None = None) -> np.ndarray:
    """Distance image: ray length from the camera centre, as the toolkit's
    ``misc.depth_im_to_dist_im_fast`` (pixel ``(x, y)`` at the image point ``(x, y)``).

    Parameters
    ----------
    depth_m : (H, W) float
        Camera-z depth, 0 = none.
    K : (3, 3)
    window : Window, optional
        Where ``depth_m`` lies in the image (default: it is the whole image).

    Returns
    -------
    (H, W) float64, 0 where the depth is 0.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    x0, y0 = (0, 0) if window is None else (window.x0, window.y0)
    h, w = depth.shape
    px = (np.arange(x0, x0 + w) - K[0, 2]) / np.float64(K[0, 0])
    py = (np.arange(y0, y0 + h) - K[1, 2]) / np.float64(K[1, 1])
    # The toolkit's formula term by term (same rounding).
    return np.sqrt((px[None, :] * depth) ** 2 + (py[:, None] * depth) ** 2 + depth**2)
