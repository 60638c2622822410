"""Training options beyond the paper: hard-negative L_seg weights, no positions, crop shift."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from u6d_bench.baselines.cor3d.data import SampleOptions, make_sample  # noqa: E402
from u6d_bench.baselines.cor3d.network import Cor3DConfig, Cor3DNet, load_model  # noqa: E402
from u6d_bench.baselines.cor3d.training import (  # noqa: E402
    TrainOptions,
    sample_loss,
    seg_weights,
    train,
)

from .toy import toy_frames  # noqa: E402

TINY = Cor3DConfig(widths=(8, 16), feat_dim=16, head_hidden=16, head_blocks=1, voxel_m=0.01)
OPTS = SampleOptions(voxel_m=0.01, crop_m=0.25, k1=10, k2=30, augment=False)


def _sample(k=0):
    frames, objects = toy_frames(1)
    return make_sample(frames[0], k, objects, OPTS, np.random.default_rng(0)), frames, objects


def test_other_labels_mark_the_other_box_and_never_the_target():
    s, frames, _ = _sample(0)
    assert s.other is not None
    assert s.other.sum() > 20  # the crop holds the second box (0.2 m away)
    assert not np.any((s.other > 0) & (s.seg > 0))
    # every 'other' voxel is near the second box's origin, none near the table far off
    t_other = frames[0].instances[1][2]
    d = np.linalg.norm(s.scene.xyz[s.other > 0] - t_other, axis=1)
    assert d.max() < 0.07


def test_seg_weights_put_the_weights_where_asked():
    s, _, _ = _sample(0)
    w = seg_weights(s, other_weight=5.0, pos_weight=2.0)
    assert np.all(w[s.other > 0] == 5.0) and np.all(w[s.seg > 0] == 2.0)
    rest = (s.other == 0) & (s.seg == 0)
    assert rest.any() and np.all(w[rest] == 1.0)
    assert np.all(seg_weights(s) == 1.0)


def test_weighted_seg_loss_is_the_weighted_mean_and_unit_weights_change_nothing():
    torch.manual_seed(0)
    net = Cor3DNet(TINY)
    s, _, _ = _sample(0)
    plain, parts = sample_loss(net, [s], lam=0.0)
    same, _ = sample_loss(net, [s], lam=0.0, seg_other_weight=1.0, seg_pos_weight=1.0)
    assert float(plain.detach()) == float(same.detach())
    hard, hard_parts = sample_loss(net, [s], lam=0.0, seg_other_weight=4.0)
    with torch.no_grad():
        f = net.embed([net.encode_inputs(s.scene), net.encode_inputs(s.obj)])
        logit = net.seg_logits(f[1], f[0]).numpy().astype(np.float64)
    y = s.seg.astype(np.float64)
    bce = np.maximum(logit, 0) - logit * y + np.log1p(np.exp(-np.abs(logit)))
    w = seg_weights(s, other_weight=4.0)
    assert float(hard.detach()) == pytest.approx((bce * w).sum() / w.sum(), rel=1e-5)
    assert float(hard.detach()) != pytest.approx(float(plain.detach()), rel=1e-6)
    assert 0.0 <= parts["seg_iou"] <= 1.0 and 0.0 <= hard_parts["seg_iou"] <= 1.0


def test_no_xyz_feeds_zeros_in_place_of_positions():
    s, _, _ = _sample(0)
    _, on = Cor3DNet(TINY).encode_inputs(s.scene)
    _, off = Cor3DNet(Cor3DConfig(**{**TINY.__dict__, "xyz_input": False})).encode_inputs(s.scene)
    assert np.abs(on[:, :3].numpy()).max() > 0.1
    assert np.all(off[:, :3].numpy() == 0.0)
    assert np.array_equal(on[:, 3:].numpy(), off[:, 3:].numpy())


def test_crop_shift_moves_the_crop():
    frames, objects = toy_frames(1)
    o = SampleOptions(voxel_m=0.01, crop_m=0.08, k1=5, k2=5, min_visible=1, crop_shift_m=0.0)
    a = make_sample(frames[0], 0, objects, o, np.random.default_rng(1))
    b = make_sample(frames[0], 0, objects, o, np.random.default_rng(2))
    # without a shift the crop is the same ball (only rotated about z): same voxel count
    assert abs(len(a.scene) - len(b.scene)) <= 0.1 * len(a.scene)
    o2 = SampleOptions(**{**o.__dict__, "crop_shift_m": 0.06})
    sizes = {len(make_sample(frames[0], 0, objects, o2, np.random.default_rng(i)).scene)
             for i in range(4)}
    assert max(sizes) - min(sizes) > 0.1 * len(a.scene)


def test_fine_tune_without_xyz_and_hard_negatives_resumes_with_its_options(tmp_path):
    frames, objects = toy_frames(2)
    torch.manual_seed(0)
    base = tmp_path / "base.pt"
    opts = TrainOptions(steps=1, batch_size=1, checkpoint_every=1,
                        samples=SampleOptions(voxel_m=0.01, crop_m=0.2, k1=10, k2=30))
    train(frames, objects, base, config=TINY, options=opts)
    out = tmp_path / "ft.pt"
    hard = TrainOptions(**{**opts.__dict__, "steps": 2, "seg_other_weight": 3.0,
                           "seg_pos_weight": 2.0})
    train(frames, objects, out, options=hard, init=base, xyz_input=False)
    net, meta = load_model(out)
    assert net.config.xyz_input is False and net.config.widths == (8, 16)
    assert meta["train_options"]["seg_other_weight"] == 3.0
    # resume: the run's own weights win over new (default) ones
    res = train(frames, objects, out, options=TrainOptions(**{**opts.__dict__, "steps": 3}),
                resume=True)
    net, meta = load_model(out)
    assert res.steps == 3 and net.config.xyz_input is False
    assert meta["train_options"]["seg_other_weight"] == 3.0
    assert meta["train_options"]["seg_pos_weight"] == 2.0
    # an old checkpoint (no xyz_input in its config) reads as xyz_input=True
    assert Cor3DConfig.from_dict({"widths": [8, 16]}).xyz_input is True
