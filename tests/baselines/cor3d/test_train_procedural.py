"""u6d-train on procedural clutter: --init then --resume; the CUDA path; the no-SPN ablation."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner

torch = pytest.importorskip("torch")

from u6d_bench.cli.train import main  # noqa: E402

TINY = ["--widths", "8,16", "--feat-dim", "16", "--head-hidden", "16", "--head-blocks", "1",
        "--voxel", "0.01", "--crop", "0.12", "--batch-size", "1", "--no-progress"]


@pytest.fixture(scope="module")
def clutter_tree(tmp_path_factory):
    from u6d_bench.datasets.synth.generate import make_synthetic

    out = tmp_path_factory.mktemp("synth") / "proc"
    return make_synthetic(out, preset="clutter-tiny", seed=4, object_set="procedural:8",
                          scenes=1, frames=1, layout="packed")


def _steps(path):
    with open(path) as fh:
        return [r["step"] for r in csv.DictReader(fh)]


def test_procedural_objects_load_as_training_data(clutter_tree):
    from u6d_bench.baselines.cor3d.data import load_training_data

    frames, objects = load_training_data([clutter_tree], voxel_m=0.01)
    assert len(frames) == 1 and set(objects) == set(range(1001, 1009))
    assert {i[0] for i in frames[0].instances} <= set(objects)
    assert frames[0].instance is not None and (frames[0].instance >= 0).any()


def test_init_then_resume_on_clutter(clutter_tree, tmp_path):
    from u6d_bench.baselines.cor3d.network import load_model

    base = tmp_path / "base.pt"
    r = CliRunner().invoke(main, ["--data", str(clutter_tree), "-o", str(base), "--steps", "1",
                                  *TINY])
    assert r.exit_code == 0, r.output
    out = tmp_path / "ft.pt"
    # --init takes the architecture of the initial model, not the command line's widths
    r = CliRunner().invoke(main, ["--data", str(clutter_tree), "-o", str(out), "--steps", "2",
                                  "--checkpoint-every", "1", "--init", str(base), *TINY,
                                  "--widths", "4,4"])
    assert r.exit_code == 0, r.output
    net, meta = load_model(out)
    assert net.config.widths == (8, 16) and meta["init"] == str(base) and meta["steps"] == 2
    net0, _ = load_model(base)
    w0 = dict(net0.named_parameters())
    assert any(not torch.equal(p, w0[k]) for k, p in net.named_parameters())  # it trained
    r = CliRunner().invoke(main, ["--data", str(clutter_tree), "-o", str(out), "--steps", "3",
                                  "--resume", "--init", str(base), *TINY])
    assert r.exit_code == 0, r.output
    assert _steps(tmp_path / "ft_loss.csv") == ["1", "2", "3"]
    assert load_model(out)[1]["steps"] == 3


def test_the_cuda_path_moves_every_tensor_to_the_device(clutter_tree, tmp_path, monkeypatch):
    """No GPU here: torch.cuda is mocked and "cuda" is mapped to the CPU, recording what
    was asked to move, so the code path that runs on a GPU is exercised."""
    from u6d_bench.baselines.cor3d.data import load_training_data
    from u6d_bench.baselines.cor3d.network import Cor3DConfig
    from u6d_bench.baselines.cor3d.training import TrainOptions, train

    asked = []
    real_tensor_to, real_module_to = torch.Tensor.to, torch.nn.Module.to

    def _map(args, kwargs):
        args = list(args)
        for i, a in enumerate(args):
            if isinstance(a, (str, torch.device)) and str(a).startswith("cuda"):
                asked.append(str(a))
                args[i] = "cpu"
        if str(kwargs.get("device", "")).startswith("cuda"):
            asked.append(str(kwargs["device"]))
            kwargs["device"] = "cpu"
        return args, kwargs

    def tensor_to(self, *args, **kwargs):
        args, kwargs = _map(args, kwargs)
        return real_tensor_to(self, *args, **kwargs)

    def module_to(self, *args, **kwargs):
        args, kwargs = _map(args, kwargs)
        return real_module_to(self, *args, **kwargs)

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.Tensor, "to", tensor_to)
    monkeypatch.setattr(torch.nn.Module, "to", module_to)
    frames, objects = load_training_data([clutter_tree], voxel_m=0.01)
    cfg = Cor3DConfig(widths=(8, 16), feat_dim=16, head_hidden=16, head_blocks=1, voxel_m=0.01)
    res = train(frames, objects, tmp_path / "g.pt", config=cfg,
                options=TrainOptions(steps=1, batch_size=1, device="cuda"))
    assert res.steps == 1
    # the model, the inputs and the targets (segmentation and pair labels) all went there
    assert asked.count("cuda") >= 4


def test_the_paper_sizes_build_and_train_one_step_on_cpu():
    """PAPER_CONFIG (64..512 channels, C = 512) on a tiny cloud: forward and backward."""
    from u6d_bench.baselines.cor3d.cloud import voxelize
    from u6d_bench.baselines.cor3d.network import PAPER_CONFIG, Cor3DNet

    net = Cor3DNet(PAPER_CONFIG)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.02, 0.02, size=(400, 3))
    cloud = voxelize(pts, PAPER_CONFIG.voxel_m, rng.uniform(size=(400, 3)))
    fa, fb = net.embed([net.encode_inputs(cloud), net.encode_inputs(cloud)])
    assert fa.shape[1] == PAPER_CONFIG.feat_dim == 512
    loss = net.seg_logits(fb, fa).mean() + net.pair_logits(
        fb, fa, torch.arange(5), torch.arange(5)).mean()
    loss.backward()
    assert all(p.grad is not None for p in net.parameters() if p.requires_grad)


def test_no_spn_segments_the_whole_scene():
    from u6d_bench.baselines.cor3d.cloud import voxelize
    from u6d_bench.baselines.cor3d.inference import (
        Cor3DPredictor,
        InferenceOptions,
        SceneEmbedding,
    )
    from u6d_bench.baselines.cor3d.network import Cor3DConfig, Cor3DNet

    net = Cor3DNet(Cor3DConfig(widths=(8,), feat_dim=8, head_hidden=8, head_blocks=0,
                               voxel_m=0.01))
    rng = np.random.default_rng(1)
    cloud = voxelize(rng.uniform(0, 0.2, size=(300, 3)), 0.01, None)
    (feat,) = net.embed([net.encode_inputs(cloud)])
    scene = SceneEmbedding(cloud, np.zeros((300, 2), dtype=np.int64), (4, 4), feat)
    obj = Cor3DPredictor(net).embed_object(1, cloud.xyz, None, _none_spec())
    seg = Cor3DPredictor(net, InferenceOptions(no_spn=True)).segment(obj, scene)
    assert seg.all() and len(seg) == len(cloud)


def _none_spec():
    from u6d_bench.symmetry.spec import SymmetrySpec

    return SymmetrySpec.none()
