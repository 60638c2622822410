"""A vectorised numpy z-buffer rasteriser: depth, per-pixel object index, normals, masks.

No OpenGL, no compiled extension. Each front-facing triangle's pixel bounding box is
expanded into candidate fragments (``np.repeat``), tested with barycentric edge
functions, and resolved with one ``np.minimum.at`` over 64-bit keys
``(depth in micrometres << 32) | triangle`` (nearest wins, ties to the lower triangle
index, so the result is deterministic). Attributes are then interpolated once per
covered pixel, perspective-correctly, from the winning triangle. A support plane (the
table) is intersected analytically per pixel rather than rasterised.

Conventions: camera frame x right, y down, z forward (OpenCV); pixel ``(u, v)`` has its
centre at integer coordinates, as BOP and OpenCV's ``K`` assume; depth is the camera z
coordinate (not the ray length), in metres; 0 where nothing was hit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from u6d_bench.errors import U6DError

#: Vertices closer than this to the camera plane are clipped (their triangles dropped).
NEAR_M = 0.01
#: Candidate fragments per batch: bounds memory (about 100 bytes each) for large images.
CHUNK = 1_500_000
_NO_HIT = np.iinfo(np.int64).max
_TRI_BITS = 32
# Tolerance on barycentric coordinates: shared edges are covered by both triangles, so
# rounding cannot open cracks (the overdraw is resolved by the z-test).
_EPS = 1e-9


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Parameters
    ----------
    K : (3, 3) float
        Intrinsics in pixels.
    width, height : int
        Image size in pixels.
    """

    K: np.ndarray
    width: int
    height: int

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) rays ``K^-1 [u, v, 1]`` (z = 1) through every pixel centre."""
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        u = (np.arange(self.width) - cx) / fx
        v = (np.arange(self.height) - cy) / fy
        rays = np.empty((self.height, self.width, 3))
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays


@dataclass(frozen=True, eq=False)
class Rendering:
    """What :func:`render` returns.

    Attributes
    ----------
    depth : (H, W) float64
        Camera-z depth in metres; 0 where no surface was hit.
    label : (H, W) int32
        Index of the visible mesh, ``len(meshes)`` for the plane, -1 for nothing.
    normal : (H, W, 3) float32
        Unit surface normals in the camera frame (interpolated vertex normals), 0 where
        nothing was hit.
    silhouettes : (M, H, W) bool
        Each mesh's full mask ignoring the other meshes (BOP's ``mask/``).
    color : (H, W, 3) float32 or None
        Vertex colours interpolated perspective-correctly (where ``vertex_colors`` was
        given; 0 elsewhere).
    """

    depth: np.ndarray
    label: np.ndarray
    normal: np.ndarray
    silhouettes: np.ndarray
    color: np.ndarray | None = None


def _triangle_setup(V: np.ndarray, F: np.ndarray, K: np.ndarray, width: int, height: int):
    """Project, cull and clip triangles; return per-triangle raster coefficients."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    z = V[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = fx * V[:, 0] / z + cx
        v = fy * V[:, 1] / z + cy
    tv = V[F]  # (T, 3, 3)
    ok = (z[F] > NEAR_M).all(axis=1)
    # Front-facing: the outward normal points towards the camera centre.
    n = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    ok &= np.einsum("ij,ij->i", n, tv[:, 0]) < 0
    tu, tw, tz = u[F], v[F], z[F]
    area = (tu[:, 1] - tu[:, 0]) * (tw[:, 2] - tw[:, 0]) - (tu[:, 2] - tu[:, 0]) * (
        tw[:, 1] - tw[:, 0]
    )
    ok &= np.abs(area) > 1e-12
    with np.errstate(invalid="ignore"):
        x0 = np.maximum(np.ceil(tu.min(axis=1)), 0)
        x1 = np.minimum(np.floor(tu.max(axis=1)), width - 1)
        y0 = np.maximum(np.ceil(tw.min(axis=1)), 0)
        y1 = np.minimum(np.floor(tw.max(axis=1)), height - 1)
    ok &= (x1 >= x0) & (y1 >= y0)
    idx = np.flatnonzero(ok)
    tu, tw, tz, area = tu[idx], tw[idx], tz[idx], area[idx]
    # Barycentrics as affine functions of the pixel: b_i = A_i x + B_i y + C_i.
    u0, u1, u2 = tu.T
    v0, v1, v2 = tw.T
    A0, B0, C0 = (v1 - v2) / area, (u2 - u1) / area, (u1 * v2 - u2 * v1) / area
    A1, B1, C1 = (v2 - v0) / area, (u0 - u2) / area, (u2 * v0 - u0 * v2) / area
    A2, B2, C2 = -A0 - A1, -B0 - B1, 1.0 - C0 - C1
    iz = 1.0 / tz
    # 1/z is affine in screen space: perspective-correct depth.
    Az = A0 * iz[:, 0] + A1 * iz[:, 1] + A2 * iz[:, 2]
    Bz = B0 * iz[:, 0] + B1 * iz[:, 1] + B2 * iz[:, 2]
    Cz = C0 * iz[:, 0] + C1 * iz[:, 1] + C2 * iz[:, 2]
    coef = np.column_stack([A0, B0, C0, A1, B1, C1, Az, Bz, Cz])
    box = np.column_stack([x0[idx], y0[idx], x1[idx], y1[idx]]).astype(np.int64)
    return idx, coef, box


def _rasterize(coef, box, tri_mesh, n_mesh, width, height):
    """Z-buffer over all candidate fragments; returns keys (H*W,) and silhouettes."""
    bw = box[:, 2] - box[:, 0] + 1
    counts = bw * (box[:, 3] - box[:, 1] + 1)
    keys = np.full(width * height, _NO_HIT, dtype=np.int64)
    sil = np.zeros((n_mesh, width * height), dtype=bool)
    ends = np.cumsum(counts)
    start_tri = 0
    while start_tri < len(counts):
        base = ends[start_tri - 1] if start_tri else 0
        stop = int(np.searchsorted(ends, base + CHUNK, side="right"))
        stop = max(stop, start_tri + 1)
        sel = np.arange(start_tri, stop)
        c = counts[sel]
        local = np.repeat(np.arange(len(sel)), c)
        off = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        tri = sel[local]
        w = bw[tri]
        px = box[tri, 0] + off % w
        py = box[tri, 1] + off // w
        k = coef[tri]
        x = px.astype(np.float64)
        y = py.astype(np.float64)
        b0 = k[:, 0] * x + k[:, 1] * y + k[:, 2]
        b1 = k[:, 3] * x + k[:, 4] * y + k[:, 5]
        inside = (b0 >= -_EPS) & (b1 >= -_EPS) & (b0 + b1 <= 1.0 + _EPS)
        iz = k[inside, 6] * x[inside] + k[inside, 7] * y[inside] + k[inside, 8]
        tri, pix = tri[inside], (py * width + px)[inside]
        zq = np.minimum(1e6 / np.maximum(iz, 1e-9), 2**30).astype(np.int64)
        np.minimum.at(keys, pix, (zq << _TRI_BITS) | tri)
        sil[tri_mesh[tri], pix] = True
        start_tri = stop
    return keys, sil


def render(
    meshes: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    camera: Camera,
    *,
    plane: tuple[np.ndarray, float] | None = None,
    vertex_colors: Sequence[np.ndarray | None] | None = None,
) -> Rendering:
    """Render triangle meshes (and optionally a plane) already in the camera frame.

    Parameters
    ----------
    meshes : sequence of (vertices (V, 3) m, faces (F, 3) int, vertex_normals (V, 3))
        Closed, outward-wound meshes in camera coordinates. Back faces are culled.
    camera : Camera
    plane : (normal (3,), offset float), optional
        The plane ``{X : normal . X = offset}`` in camera coordinates (metres), drawn
        behind the meshes wherever a pixel ray meets it in front of the camera.
    vertex_colors : sequence of ((V, 3) float or None), optional
        Per mesh, colours to interpolate into ``Rendering.color`` (None: black).

    Returns
    -------
    Rendering
    """
    W, H = int(camera.width), int(camera.height)
    if W < 1 or H < 1:
        raise U6DError(f"image size must be positive, got {W}x{H}")
    K = np.asarray(camera.K, dtype=np.float64)
    n_mesh = len(meshes)
    if n_mesh:
        sizes = [len(m[0]) for m in meshes]
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        V = np.concatenate([np.asarray(m[0], dtype=np.float64) for m in meshes])
        N = np.concatenate([np.asarray(m[2], dtype=np.float64) for m in meshes])
        F = np.concatenate([np.asarray(m[1], dtype=np.int64) + o for m, o in zip(meshes, offsets)])
        mesh_of_face = np.repeat(np.arange(n_mesh), [len(m[1]) for m in meshes])
        C = None
        if vertex_colors is not None:
            C = np.concatenate([
                np.zeros((n, 3)) if c is None else np.asarray(c, dtype=np.float64).reshape(n, 3)
                for c, n in zip(vertex_colors, sizes)])
    else:
        C = None
        V, N = np.zeros((0, 3)), np.zeros((0, 3))
        F, mesh_of_face = np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    if len(F) >= 2**31:
        raise U6DError(f"too many triangles to render ({len(F)})")

    idx, coef, box = _triangle_setup(V, F, K, W, H)
    keys, sil = _rasterize(coef, box, mesh_of_face[idx], n_mesh, W, H)

    depth = np.zeros(W * H)
    label = np.full(W * H, -1, dtype=np.int32)
    normal = np.zeros((W * H, 3), dtype=np.float32)
    color = None if C is None else np.zeros((W * H, 3), dtype=np.float32)

    hit = np.flatnonzero(keys != _NO_HIT)
    if len(hit):
        t = (keys[hit] & ((1 << _TRI_BITS) - 1)).astype(np.int64)
        x = (hit % W).astype(np.float64)
        y = (hit // W).astype(np.float64)
        k = coef[t]
        b = np.empty((len(hit), 3))
        b[:, 0] = k[:, 0] * x + k[:, 1] * y + k[:, 2]
        b[:, 1] = k[:, 3] * x + k[:, 4] * y + k[:, 5]
        b[:, 2] = 1.0 - b[:, 0] - b[:, 1]
        np.clip(b, 0.0, 1.0, out=b)
        face = F[idx[t]]
        iz = 1.0 / V[face, 2]
        wz = b * iz  # perspective-correct weights (unnormalised)
        z = 1.0 / wz.sum(axis=1)
        wz *= z[:, None]
        n = np.einsum("pi,pij->pj", wz, N[face])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        depth[hit] = z
        label[hit] = mesh_of_face[idx[t]]
        normal[hit] = n
        if color is not None:
            color[hit] = np.einsum("pi,pij->pj", wz, C[face])

    if plane is not None:
        pn = np.asarray(plane[0], dtype=np.float64)
        pn = pn / np.linalg.norm(pn)
        rays = camera.pixel_rays().reshape(-1, 3)
        denom = rays @ pn
        with np.errstate(divide="ignore", invalid="ignore"):
            zp = float(plane[1]) / np.linalg.norm(plane[0]) / denom
        on_plane = np.isfinite(zp) & (zp > NEAR_M)
        # Meshes win ties: objects rest on the plane, their contact is numerically on it.
        on_plane &= (label < 0) | (zp < depth - 1e-6)
        depth[on_plane] = zp[on_plane]
        label[on_plane] = n_mesh
        # The side facing the camera: from the plane towards the camera centre.
        facing = -pn if float(plane[1]) > 0 else pn
        normal[on_plane] = facing.astype(np.float32)

    return Rendering(
        depth=depth.reshape(H, W),
        label=label.reshape(H, W),
        normal=normal.reshape(H, W, 3),
        silhouettes=sil.reshape(n_mesh, H, W),
        color=None if color is None else color.reshape(H, W, 3),
    )
