"""Scene preparation (baselines.scene): depth back-projection, voxel thinning, table plane,
DBSCAN clustering, normals, the shared options, and the visible-surface score."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from u6d_bench.baselines.model import ModelCloud
from u6d_bench.baselines.scene import (
    SCENE_DEFAULTS,
    SceneOptions,
    backproject,
    candidate_clusters,
    estimate_normals,
    euclidean_clusters,
    fit_plane_ransac,
    remove_plane,
    scene_clusters,
    visible_inlier_ratio,
    voxel_downsample,
)
from u6d_bench.geometry.transforms import rotation_about_axis

from ._scenes import H, K, W, blob_mesh, render_depth


def test_backproject_inverts_projection():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 1.5, (H, W))
    depth[rng.random((H, W)) < 0.2] = 0
    pts, pix = backproject(depth, K)
    assert len(pts) == (depth > 0).sum()
    uv = pts[:, :2] / pts[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    np.testing.assert_allclose(uv, pix, atol=1e-9)
    np.testing.assert_allclose(pts[:, 2], depth[pix[:, 1], pix[:, 0]])
    assert len(backproject(depth, K, max_depth_m=1.0)[0]) == ((depth > 0) & (depth <= 1)).sum()


def test_voxel_downsample_matches_a_dict_reference():
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.1, 0.1, (3000, 3))
    out = voxel_downsample(p, 0.02)
    ref = {}
    for q in p:
        ref.setdefault(tuple(np.floor(q / 0.02).astype(int)), []).append(q)
    expect = np.array([np.mean(ref[k], axis=0) for k in sorted(ref)])
    np.testing.assert_allclose(out, expect, atol=1e-12)


def test_voxel_downsample_sums_are_those_of_add_at():
    """The per-voxel sums are np.add.at's (its earlier code) to the bit, duplicates too."""
    rng = np.random.default_rng(2)
    p = rng.normal(size=(5000, 3)) * 0.3
    p = np.concatenate([p, p[:700], np.round(p[:300], 2)])[rng.permutation(5700)]
    for voxel in (0.004, 0.01, 0.05):
        out, inverse = voxel_downsample(p, voxel, return_inverse=True)
        sums = np.zeros((len(out), 3))
        np.add.at(sums, inverse, p)
        counts = np.bincount(inverse)
        assert out.tobytes() == (sums / counts[:, None]).tobytes()
    empty, inv = voxel_downsample(np.zeros((0, 3)), 0.01, return_inverse=True)
    assert empty.shape == (0, 3) and len(inv) == 0


def _dbscan_reference(p, eps, min_samples):
    """Slow DBSCAN with borders joining their nearest core point: partition as sets."""
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    core = (d <= eps).sum(1) >= min_samples
    label = -np.ones(len(p), int)
    c = 0
    for i in range(len(p)):
        if core[i] and label[i] < 0:
            stack = [i]
            label[i] = c
            while stack:
                j = stack.pop()
                for k in np.nonzero((d[j] <= eps) & core & (label < 0))[0]:
                    label[k] = c
                    stack.append(k)
            c += 1
    for i in np.nonzero(~core)[0]:
        dd = np.where(core, d[i], np.inf)
        if dd.min() <= eps:
            label[i] = label[np.argmin(dd)]
    return {frozenset(np.nonzero(label == k)[0].tolist()) for k in range(c)}


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), min_samples=st.integers(1, 6))
def test_clusters_match_slow_dbscan(seed, min_samples):
    rng = np.random.default_rng(seed)
    centers = rng.uniform(-0.3, 0.3, (4, 3))
    p = np.concatenate([c + rng.normal(0, 0.02, (40, 3)) for c in centers])
    p = np.concatenate([p, rng.uniform(-0.4, 0.4, (20, 3))])
    labels = euclidean_clusters(p, 0.03, min_samples)
    got = {frozenset(np.nonzero(labels == k)[0].tolist()) for k in range(labels.max() + 1)}
    assert got == _dbscan_reference(p, 0.03, min_samples)
    sizes = np.bincount(labels[labels >= 0])
    assert np.all(np.diff(sizes) <= 0)  # 0 = largest


def test_plane_ransac_finds_the_table_and_keeps_isolated_objects():
    rng = np.random.default_rng(2)
    n = np.array([0.0, 0.6, 0.8])
    table = rng.uniform(-0.4, 0.4, (4000, 3))
    table -= np.outer(table @ n - (-0.6), n)  # plane n.x = -0.6, camera at origin above it
    table += rng.normal(0, 0.002, table.shape)
    objs = rng.uniform(-0.05, 0.05, (600, 3)) + (-0.6 + 0.08) * n
    pts = np.concatenate([table, objs])
    plane = fit_plane_ransac(pts, 0.01, seed=0)
    assert abs(abs(plane.normal @ n) - 1) < 1e-3
    assert plane.inliers[:4000].mean() > 0.99
    keep = remove_plane(pts, 0.01, seed=0, min_extent_m=0.2)
    assert keep[:4000].sum() < 20 and keep[4000:].mean() > 0.95
    # objects alone: their faces are planes, but not tables
    assert remove_plane(objs, 0.01, seed=0, min_extent_m=0.2).all()


def test_normals_of_a_sphere_point_outward():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(2000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    nrm = estimate_normals(p, 12)
    assert np.mean(np.einsum("ni,ni->n", nrm, p)) > 0.99


def test_visible_ratio_prefers_the_true_pose():
    import trimesh

    mesh = blob_mesh(8)
    pts, face = trimesh.sample.sample_surface(mesh, 1500, seed=1)
    model = ModelCloud.from_points(np.asarray(pts), mesh.face_normals[face])
    R = rotation_about_axis([1.0, 2.0, 0.5], 0.7)
    t = np.array([0.0, 0.0, 0.5])
    depth = render_depth([mesh], [(R, t)])
    wrong_R = rotation_about_axis([0.0, 1.0, 0.0], np.pi) @ R
    far = t + [0, 0, 0.05]
    s = visible_inlier_ratio(
        model, np.stack([R, wrong_R, R]), np.stack([t, t, far]), depth, K, 0.01
    )
    assert s[0] > 0.7
    assert s[0] > s[1] and s[0] > s[2]
    off = visible_inlier_ratio(model, R, t + [5.0, 0, 0], depth, K, 0.01)
    assert off[0] == 0  # nothing of the model projects into the image


def test_scene_options_are_the_estimators_options():
    from u6d_bench.baselines.dbscan_icp import DbscanIcp
    from u6d_bench.baselines.fpfh_ransac import FpfhRansac

    assert SCENE_DEFAULTS == {f: getattr(SceneOptions(), f) for f in SCENE_DEFAULTS}
    for cls in (DbscanIcp, FpfhRansac):  # every scene option is an estimator option
        assert {k: cls.defaults[k] for k in SCENE_DEFAULTS} == SCENE_DEFAULTS
    est = DbscanIcp(voxel_m="0.004", remove_plane="false", n_starts="8")
    o = SceneOptions.from_options(est.options)  # the others (n_starts, ...) are not its
    assert o == SceneOptions(voxel_m=0.004, remove_plane=False)
    assert o.min_table_extent_m([0.1, 0.25]) == 1.5 * 0.25
    assert o.min_table_extent_m([]) == 0.0


def test_scene_clusters_read_options_or_a_mapping_alike():
    rng = np.random.default_rng(5)
    depth = np.zeros((H, W))
    depth[40:90, 50:110] = 0.6 + rng.normal(0, 1e-4, (50, 60))  # a box front
    depth[120:200, 180:260] = 0.9  # a wall patch
    opts = dict(SCENE_DEFAULTS, remove_plane=False)
    a = scene_clusters(depth, K, opts, np.random.default_rng(0))
    b = scene_clusters(depth, K, SceneOptions(remove_plane=False), np.random.default_rng(0))
    assert len(a) == len(b) == 2
    for (ca, ra), (cb, rb) in zip(a, b):
        np.testing.assert_array_equal(ca, cb)
        np.testing.assert_array_equal(ra, rb)
    # a mapping without oversize_fallback has no fallback (as before SceneOptions)
    no_fallback = {k: v for k, v in opts.items() if k != "oversize_fallback"}
    assert candidate_clusters(a, 0.01, no_fallback) == []
    assert candidate_clusters(a, 0.01, SceneOptions(oversize_fallback=40.0)) != []
