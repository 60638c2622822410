"""The 3DCor inference path: depth -> voxels -> segmentation -> pairs -> PROSAC -> pose."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

torch = pytest.importorskip("torch")

from u6d_bench.baselines.cor3d.estimator import Cor3DEstimator  # noqa: E402
from u6d_bench.baselines.cor3d.inference import Cor3DPredictor, InferenceOptions  # noqa: E402
from u6d_bench.baselines.cor3d.network import Cor3DConfig, Cor3DNet, save_checkpoint  # noqa: E402
from u6d_bench.geometry.transforms import random_rotations  # noqa: E402
from u6d_bench.records import Frame, ObjectModel  # noqa: E402
from u6d_bench.symmetry.spec import SymmetrySpec  # noqa: E402

K = np.array([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]])
H, W = 120, 160
TINY = Cor3DConfig(widths=(8, 16), feat_dim=16, head_hidden=16, head_blocks=1, voxel_m=0.006)


def _render(points, colours):
    """Z-buffer splat of camera-frame points: depth (H, W) m, rgb (H, W, 3) uint8, id image."""
    uvz = points @ K.T
    u = np.round(uvz[:, 0] / uvz[:, 2]).astype(int)
    v = np.round(uvz[:, 1] / uvz[:, 2]).astype(int)
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    depth = np.full((H, W), np.inf)
    order = np.argsort(-points[ok, 2])  # far first; near ones overwrite
    idx = np.nonzero(ok)[0][order]
    depth[v[idx], u[idx]] = points[idx, 2]
    who = np.full((H, W), -1)
    who[v[idx], u[idx]] = idx
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[v[idx], u[idx]] = (colours[idx] * 255).astype(np.uint8)
    depth[~np.isfinite(depth)] = 0
    return depth.astype(np.float32), rgb, who


@pytest.fixture(scope="module")
def scene():
    mesh = trimesh.creation.box((0.09, 0.06, 0.04))
    model = np.asarray(trimesh.sample.sample_surface(mesh, 20000, seed=0)[0])
    R = random_rotations(1, 5)[0]
    t = np.array([0.01, -0.005, 0.5])
    g = np.stack(np.meshgrid(np.linspace(-0.2, 0.2, 400), np.linspace(-0.15, 0.15, 300)), -1)
    plane = np.concatenate([g.reshape(-1, 2), np.full((g.size // 2, 1), 0.56)], 1)
    obj_cam = model @ R.T + t
    pts = np.concatenate([plane, obj_cam])
    col = np.concatenate([np.full((len(plane), 3), 0.5), np.tile([0.9, 0.1, 0.1], (len(model), 1))])
    depth, rgb, who = _render(pts, col)
    mask = who >= len(plane)
    return model, R, t, depth, rgb, mask


def test_oracle_matches_recover_the_pose(scene):
    """With a perfect OSCN (GT-consistent pairs score high) and the GT mask, PROSAC and the
    sampling around it must recover the pose to well under the inlier threshold."""
    model, R, t, depth, rgb, mask = scene
    torch.manual_seed(0)
    net = Cor3DNet(TINY).eval()
    pred = Cor3DPredictor(net, InferenceOptions(n_pairs=20000, min_component_px=5))
    obj = pred.embed_object(1, model, None, SymmetrySpec.none())
    sc = pred.embed_scene(rgb, depth, K)

    def oracle(f_obj, f_scene, oi, si):
        a = obj.cloud.xyz[oi.numpy()] @ R.T + t
        d = np.linalg.norm(a - sc.cloud.xyz[si.numpy()], axis=1)
        return torch.from_numpy(np.where(d < 0.006, 5.0, -5.0)).float()

    net.pair_logits = oracle
    res = pred.estimate(obj, sc, np.random.default_rng(0), mask=mask)
    assert res is not None and res.n_inliers >= 3
    assert np.linalg.norm(res.t - t) < 0.005
    ang = np.degrees(np.arccos(np.clip((np.trace(res.R.T @ R) - 1) / 2, -1, 1)))
    assert ang < 5.0
    # the optional ICP refinement keeps a good pose good
    pred_icp = Cor3DPredictor(net, InferenceOptions(n_pairs=20000, min_component_px=5,
                                                    refine_icp=True))
    res2 = pred_icp.estimate(obj, sc, np.random.default_rng(0), mask=mask)
    assert np.linalg.norm(res2.t - t) < 0.005


def test_estimator_runs_end_to_end_with_a_checkpoint(scene, tmp_path):
    model, R, t, depth, rgb, mask = scene
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "tiny.pt", Cor3DNet(TINY))
    obj = ObjectModel(obj_id=3, name="box", points=model[:2000], spec=SymmetrySpec.none())
    est = Cor3DEstimator(seed=0, weights=str(path), n_pairs=2000, max_iters=200)
    est.setup({3: obj})
    frame = Frame(scene_id=1, im_id=2, K=K, width=W, height=H)
    out = est.estimate(frame, rgb, depth, [3])
    again = est.estimate(frame, rgb, depth, [3])
    assert len(out) <= 1
    for e, f in zip(out, again):  # deterministic per frame
        assert e.obj_id == 3 and np.allclose(e.R @ e.R.T, np.eye(3), atol=1e-6)
        assert np.array_equal(e.R, f.R) and np.array_equal(e.t_m, f.t_m)
    assert est.estimate(frame, rgb, np.zeros_like(depth), [3]) == []
    assert len(est.describe()["options"]["weights_sha256"]) == 64


def test_default_weights_are_the_shipped_checkpoint():
    from u6d_bench.baselines.cor3d.estimator import DEFAULT_WEIGHTS
    from u6d_bench.baselines.cor3d.network import load_model

    assert Cor3DEstimator().weights_path() == DEFAULT_WEIGHTS
    assert DEFAULT_WEIGHTS.stat().st_size < 20 * 2**20
    net, meta = load_model(DEFAULT_WEIGHTS)
    assert meta["steps"] > 0 and net.config.voxel_m > 0


def test_segment_mask_is_the_pixels_of_the_segmented_voxels(scene):
    """The 2D stage (``--masks-out``): every pixel of a segmented voxel, none other; a
    segment fed the GT mask gives back about that mask."""
    model, R, t, depth, rgb, mask = scene
    torch.manual_seed(0)
    pred = Cor3DPredictor(Cor3DNet(TINY).eval(), InferenceOptions(min_component_px=5))
    sc = pred.embed_scene(rgb, depth, K)
    obj = pred.embed_object(1, model, None, SymmetrySpec.none())

    def seg_of(voxels):
        res = type("R", (), {"segment": voxels})()
        return Cor3DEstimator._segment_mask(sc, res)

    every = seg_of(np.arange(len(sc.cloud)))
    assert np.array_equal(every, depth > 0)
    assert not seg_of(np.zeros(0, dtype=np.int64)).any() and not seg_of(None).any()
    from_gt = seg_of(np.nonzero(pred.segment(obj, sc, mask))[0])
    iou = (from_gt & mask).sum() / (from_gt | mask).sum()
    assert iou > 0.8


def test_estimator_keeps_one_segment_per_estimate(scene, tmp_path):
    model, R, t, depth, rgb, mask = scene
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "tiny.pt", Cor3DNet(TINY))
    obj = ObjectModel(obj_id=3, name="box", points=model[:2000], spec=SymmetrySpec.none())
    est = Cor3DEstimator(seed=0, weights=str(path), n_pairs=2000, max_iters=200,
                         use_masks=True)
    est.setup({3: obj})
    frame = Frame(scene_id=1, im_id=2, K=K, width=W, height=H)
    out = est.estimate(frame, rgb, depth, [3], {3: mask})
    segs = est.segments()
    assert len(out) == len(segs) == 1
    assert segs[0].obj_id == 3 and segs[0].score == out[0].score
    assert segs[0].mask.shape == (H, W) and (segs[0].mask <= (depth > 0)).all()
    est.estimate(frame, rgb, np.zeros_like(depth), [3])
    assert est.segments() == []  # no stale segments of the previous image
