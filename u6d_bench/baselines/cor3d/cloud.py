"""Coloured point clouds for 3DCor: voxelisation with colours and point -> voxel maps (numpy)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from u6d_bench.baselines.scene import voxel_downsample
from u6d_bench.errors import U6DError


@dataclass(frozen=True, eq=False)
class VoxelCloud:
    """One point per occupied voxel.

    Attributes
    ----------
    coords : (V, 3) int64
        Voxel indices ``floor(x / voxel_m)`` (unique rows).
    xyz : (V, 3) float64
        Centroid of the points in each voxel, metres.
    rgb : (V, 3) float64 or None
        Mean colour in [0, 1].
    inverse : (N,) int64
        Voxel of each input point.
    voxel_m : float
    """

    coords: np.ndarray
    xyz: np.ndarray
    rgb: np.ndarray | None
    inverse: np.ndarray
    voxel_m: float

    def __len__(self) -> int:
        return len(self.coords)


def voxelize(xyz: np.ndarray, voxel_m: float, rgb: np.ndarray | None = None) -> VoxelCloud:
    """Group points into voxels of edge ``voxel_m`` (metres); centroids and mean colours.

    Parameters
    ----------
    xyz : (N, 3) float, metres
    voxel_m : float > 0
    rgb : (N, 3) float in [0, 1], optional

    Returns
    -------
    VoxelCloud, voxels sorted by index (deterministic).
    """
    if not voxel_m > 0:
        raise U6DError(f"voxel size must be > 0 m, got {voxel_m}")
    p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    keys = np.floor(p / voxel_m).astype(np.int64)
    if len(p) == 0:
        z = np.zeros((0, 3))
        return VoxelCloud(keys, z, None if rgb is None else z, np.zeros(0, np.int64), voxel_m)
    # a grid this wide is far points or a wrong unit, not a scene (the network's voxel
    # keys hold even fewer bits): say so here, with the fix
    span = keys.max(axis=0) - keys.min(axis=0)
    if span.max() >= 1 << 21:
        raise U6DError(f"cloud spans {span.max()} voxels of {voxel_m} m: too large a grid",
                       hint="drop far points (max depth) or use larger voxels.")
    # the classical baselines' voxel grid: same voxels, same (index) order, same centroids
    cent, inverse = voxel_downsample(p, voxel_m, return_inverse=True)
    n = len(cent)
    coords = np.empty((n, 3), dtype=np.int64)
    coords[inverse] = keys  # every point of a voxel has its index
    col = None
    if rgb is not None:
        counts = np.bincount(inverse, minlength=n)
        c = np.asarray(rgb, dtype=np.float64).reshape(-1, 3)
        col = np.stack([np.bincount(inverse, c[:, a], n) for a in range(3)], 1) / counts[:, None]
    return VoxelCloud(coords, cent, col, inverse, float(voxel_m))


def colours_at(rgb_image: np.ndarray | None, pixels: np.ndarray) -> np.ndarray | None:
    """Colours in [0, 1] of (N, 2) (u, v) pixels of an (H, W, 3) uint8 image (None -> None)."""
    if rgb_image is None:
        return None
    img = np.asarray(rgb_image)
    if img.ndim != 3 or img.shape[2] < 3:
        raise U6DError(f"rgb image must be (H, W, 3), got shape {img.shape}")
    return img[pixels[:, 1], pixels[:, 0], :3].astype(np.float64) / 255.0


def object_cloud(obj, n_points: int = 20000, seed: int = 0):
    """Dense model-frame points (metres) and colours of an object, for the backbone.

    Samples the mesh surface (with its texture or vertex colours where it has them) when
    ``obj.mesh_path`` loads, else uses the evaluation points ``obj.points`` without colour.

    Returns
    -------
    xyz : (M, 3) float64, metres; rgb : (M, 3) float64 in [0, 1] or None
    """
    if obj.mesh_path is not None:
        try:
            mesh = obj.load_mesh()
            return _sample_mesh(mesh, n_points, seed)
        except U6DError:
            raise
        except Exception:  # a mesh trimesh cannot sample with colour: fall back below
            pass
    if obj.points is None or len(obj.points) == 0:
        raise U6DError("object has neither a mesh nor evaluation points", obj=obj.obj_id)
    return np.asarray(obj.points, dtype=np.float64), None


def _sample_mesh(mesh, n_points: int, seed: int):
    import trimesh

    if isinstance(mesh, trimesh.Scene):
        mesh = mesh.dump(concatenate=True)
    try:
        pts, _, col = trimesh.sample.sample_surface(mesh, n_points, sample_color=True, seed=seed)
        rgb = None if col is None else np.asarray(col, dtype=np.float64)[:, :3] / 255.0
    except Exception:
        pts, _ = trimesh.sample.sample_surface(mesh, n_points, seed=seed)
        rgb = None
    if rgb is None and getattr(mesh.visual, "kind", None) == "vertex":
        vc = np.asarray(mesh.visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
        from scipy.spatial import cKDTree

        _, idx = cKDTree(mesh.vertices).query(pts)
        rgb = vc[idx]
    return np.asarray(pts, dtype=np.float64), rgb
