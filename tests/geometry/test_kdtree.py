"""The cached nearest-neighbour index: exact distances, built once per points array."""

from __future__ import annotations

import numpy as np

from tests.metrics.points import load_points
from u6d_bench.geometry.kdtree import model_index


def test_cache_is_keyed_by_content():
    pts = load_points("lmo_obj_000011_glue")
    a = model_index(pts)
    assert model_index(pts.copy()) is a
    assert model_index(pts + 1e-9) is not a
    assert not a.points.flags.writeable


def test_certified_grid_gives_exact_nearest_distances():
    pts = load_points("lmo_obj_000010_eggbox")
    idx = model_index(pts)
    rng = np.random.default_rng(3)
    near = pts[rng.integers(len(pts), size=3000)] + rng.normal(size=(3000, 3)) * 0.004
    far = rng.normal(size=(500, 3)) * 0.5
    on = pts[:200]
    q = np.concatenate([near, far, on])
    got = idx.nearest_distance(q)
    brute = np.linalg.norm(q[:, None] - pts[None], axis=2).min(axis=1)
    np.testing.assert_allclose(got, brute, rtol=0, atol=1e-15)
    assert (got[-200:] < 1e-15).all()
    # The certificate settles a real share of near-surface queries without the tree.
    assert 0.05 < idx.certified_fraction() < 1.0


def test_order_is_a_permutation():
    pts = load_points("ycbv_005_tomato_soup_can")
    order = model_index(pts).order
    assert sorted(order.tolist()) == list(range(len(pts)))
