"""cor3d.cloud.voxelize, built on baselines.scene.voxel_downsample: the same voxels, order,
centroids and colours, to the bit, as the packed-key version the checkpoint was trained with."""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.baselines.cor3d.cloud import voxelize
from u6d_bench.errors import U6DError


def _packed_reference(xyz, voxel_m, rgb):
    """voxelize as it was before it reused voxel_downsample (21 bits per axis, bincount)."""
    p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    keys = np.floor(p / voxel_m).astype(np.int64)
    lo = keys.min(axis=0)
    k = keys - lo
    packed = (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]
    uniq, inverse, counts = np.unique(packed, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    mask = (1 << 21) - 1
    coords = np.stack([uniq >> 42, (uniq >> 21) & mask, uniq & mask], axis=1) + lo
    n = len(coords)
    cent = np.stack([np.bincount(inverse, p[:, a], n) for a in range(3)], 1) / counts[:, None]
    col = None
    if rgb is not None:
        c = np.asarray(rgb, dtype=np.float64).reshape(-1, 3)
        col = np.stack([np.bincount(inverse, c[:, a], n) for a in range(3)], 1) / counts[:, None]
    return coords, cent, col, inverse


def _clouds():
    for seed in range(12):
        rng = np.random.default_rng(seed)
        voxel = [0.002, 0.006, 0.01, 0.05][seed % 4]
        p = rng.normal(size=(400, 3)) * rng.uniform(0.005, 0.5) + rng.uniform(-1, 1, 3)
        grid = rng.integers(-20, 20, (60, 3)) * voxel  # on voxel faces: floor's ties
        p = np.concatenate([p, p[:80], grid, grid[:10]])  # and exact duplicates
        rgb = None if seed % 3 == 0 else rng.random((len(p), 3))
        yield p[rng.permutation(len(p))], voxel, rgb
    yield np.array([[0.1, -0.2, 0.3]]), 0.006, np.array([[0.2, 0.4, 0.6]])  # one point
    yield np.full((7, 3), 0.012), 0.006, None  # one voxel, all on its corner


@pytest.mark.parametrize("case", range(14))
def test_voxelize_is_bit_identical_to_the_packed_version(case):
    xyz, voxel, rgb = list(_clouds())[case]
    got = voxelize(xyz, voxel, rgb)
    coords, cent, col, inverse = _packed_reference(xyz, voxel, rgb)
    np.testing.assert_array_equal(got.coords, coords)
    assert got.coords.dtype == np.int64 and got.inverse.dtype == np.int64
    np.testing.assert_array_equal(got.inverse, inverse)
    assert got.xyz.tobytes() == cent.tobytes()
    assert (got.rgb is None) == (col is None)
    if col is not None:
        assert got.rgb.tobytes() == col.tobytes()
    assert got.voxel_m == voxel


def test_voxelize_edge_cases_keep_their_behaviour():
    empty = voxelize(np.zeros((0, 3)), 0.01, np.zeros((0, 3)))
    assert len(empty) == 0 and empty.xyz.shape == (0, 3) and empty.rgb.shape == (0, 3)
    assert empty.coords.shape == (0, 3) and empty.coords.dtype == np.int64
    assert empty.inverse.shape == (0,) and empty.inverse.dtype == np.int64
    assert voxelize(np.zeros((0, 3)), 0.01).rgb is None
    with pytest.raises(U6DError, match="voxel size must be > 0"):
        voxelize(np.zeros((3, 3)), 0.0)
    with pytest.raises(U6DError, match="too large a grid"):
        voxelize(np.array([[0.0, 0, 0], [3e4, 0, 0]]), 0.01)
