"""GraspNet-1Billion loader on a miniature tree in the real layout."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.io

from tests.datasets._dataset_trees import write_graspnet_xml
from u6d_bench.datasets.base import dataset_for_bundle, open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.graspnet import GraspNetDataset
from u6d_bench.errors import U6DError, U6DWarning

#: The miniature tree of these tests (tests/conftest.py: dataset_tree, dataset_copy).
DATASET_TREE = "graspnet"


def _no_images(monkeypatch):
    import PIL.Image

    def boom(*a, **k):
        raise AssertionError("an image was read")

    monkeypatch.setattr(PIL.Image, "open", boom)


def test_frames_and_gt_match_the_files(dataset_tree, monkeypatch):
    root, truth = dataset_tree
    _no_images(monkeypatch)
    ds = open_dataset("graspnet", root, split="novel", scenes=[160, 161])
    assert ds.name == "novel" and ds.camera == "realsense"
    frames = list(ds.frames())
    assert [(f.scene_id, f.im_id) for f in frames] == [(s, i) for s in (160, 161) for i in range(3)]
    f = frames[4]
    assert f.width == 1280 and f.height == 720 and f.depth_scale_mm == 1.0
    assert np.allclose(f.K, [[927.17, 0, 651.32], [0, 927.37, 349.62], [0, 0, 1]])
    assert f.rgb_path.as_posix().endswith("scenes/scene_0161/realsense/rgb/0001.png")
    assert f.mask_path.as_posix().endswith("realsense/label/0001.png")
    for fr in frames:
        got = ds.gt(fr)
        want = truth[("realsense", fr.scene_id, fr.im_id)]
        assert [g.obj_id for g in got] == [w[0] for w in want]  # 0-based ids
        for g, (_, R, t) in zip(got, want):
            assert np.allclose(g.R, R, atol=1e-6) and np.allclose(g.t_m, t)
            assert np.isnan(g.visib_fract)
    objs = ds.objects()
    assert sorted(objs) == [0, 1] and objs[0].units == "m"
    assert objs[1].mesh_path.as_posix().endswith("models/001/nontextured.ply")
    assert ds.disagreements == []


def test_kinect_and_split_aliases(dataset_tree):
    root, _ = dataset_tree
    ds = GraspNetDataset(root, split="test_novel", camera="kinect", scenes=[160])
    assert ds.split == "novel" and ds.name == "novel-kinect"
    f = next(ds.frames())
    assert f.K[0, 0] == pytest.approx(631.55) and f.camera == "kinect"


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"split": "nvel"}, "unknown GraspNet split 'nvel'.*novel"),
        ({"camera": "zed"}, "unknown GraspNet camera 'zed'.*realsense or kinect"),
        ({}, r"28 scene folder\(s\) of split 'novel' are missing: scene_\{162-189\}.*--scenes"),
        ({"scenes": [100]}, r"scenes \[100\] are not in GraspNet split 'novel'"),
    ],
)
def test_bad_arguments(dataset_tree, kw, message):
    root, _ = dataset_tree
    with pytest.raises(U6DError, match=message):
        GraspNetDataset(root, **kw)


def test_missing_root(tmp_path):
    with pytest.raises(U6DError, match="graspnet dataset folder not found"):
        GraspNetDataset(tmp_path / "nope")
    with pytest.raises(U6DError, match="scenes folder not found"):
        GraspNetDataset(tmp_path)


def test_build_round_trip(dataset_tree, tmp_path):
    root, truth = dataset_tree
    ds = GraspNetDataset(root, split="novel", scenes=[160, 161])
    b = build_bundle(ds, tmp_path / "n.u6d", assume_asymmetric=True, n_points=500)
    assert b.split == "novel" and b.camera == "realsense" and b.source == "graspnet"
    assert len(b.images) == 6 and len(b.gt) == 12
    assert b.manifest["annotation_disagreements"] == 0
    assert b.manifest["scenes"] == "160-161"
    for k in range(len(b.gt)):
        s, i, o = int(b.gt.scene_id[k]), int(b.gt.im_id[k]), int(b.gt.obj_id[k])
        ((_, R, t),) = [w for w in truth[("realsense", s, i)] if w[0] == o]
        assert np.allclose(b.gt.R[k], R, atol=1e-6) and np.allclose(b.gt.t_m[k], t)
    assert b.objects[0].points.shape == (500, 3)
    # deterministic: building again gives identical bytes
    b2 = build_bundle(ds, tmp_path / "n2.u6d", assume_asymmetric=True, n_points=500)
    assert (tmp_path / "n.u6d").read_bytes() == (tmp_path / "n2.u6d").read_bytes()
    assert b2.sha256 == b.sha256
    # the bundle reopens its own subset of the tree (u6d-predict reads images through it)
    again = dataset_for_bundle(b)
    assert [(f.scene_id, f.im_id) for f in again.frames()] == [
        (int(s), int(i)) for s, i in zip(b.images.scene_id, b.images.im_id)
    ]


def test_xml_disagreement_is_reported(dataset_copy, tmp_path):
    root, truth = dataset_copy
    inst = truth[("realsense", 160, 1)]
    moved = [(o, R, t + (np.array([0.01, 0, 0]) if o == 1 else 0)) for o, R, t in inst]
    write_graspnet_xml(root / "scenes/scene_0160/realsense/annotations/0001.xml", moved)
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.warns(U6DWarning, match=r"0001\.xml \(object 1\).*10\.0 mm.*using the \.mat"):
        b = build_bundle(ds, tmp_path / "x.u6d", assume_asymmetric=True, n_points=100)
    assert b.manifest["annotation_disagreements"] == 1
    # the .mat pose is the one used
    k = np.flatnonzero((b.gt.im_id == 1) & (b.gt.obj_id == 1) & (b.gt.scene_id == 160))[0]
    assert np.allclose(b.gt.t_m[k], inst[1][2])
    # and without the cross-check nothing is reported
    with warnings.catch_warnings():
        warnings.simplefilter("error", U6DWarning)
        ds = GraspNetDataset(root, scenes=[160], check_annotations=False)
        build_bundle(ds, tmp_path / "y.u6d", assume_asymmetric=True, n_points=100)


def test_xml_object_set_disagreement(dataset_copy, tmp_path):
    root, truth = dataset_copy
    write_graspnet_xml(
        root / "scenes/scene_0160/realsense/annotations/0002.xml", truth[("realsense", 160, 2)][:1]
    )
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.warns(U6DWarning, match=r"objects differ: meta \.mat has \[0, 1\], XML has \[0\]"):
        for f in ds.frames():
            ds.gt(f)


def test_corrupt_mat(dataset_copy, tmp_path):
    root, _ = dataset_copy
    p = root / "scenes/scene_161/realsense/meta/0002.mat".replace("scene_161", "scene_0161")
    p.write_bytes(p.read_bytes()[:60])
    ds = GraspNetDataset(root, scenes=[160, 161])
    with pytest.raises(U6DError, match=r"scene_0161/realsense/meta/0002\.mat: cannot read \.mat"):
        build_bundle(ds, tmp_path / "c.u6d", assume_asymmetric=True)
    assert not (tmp_path / "c.u6d").exists()
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]


def test_mat_with_wrong_shapes_and_ids(dataset_copy, tmp_path):
    root, _ = dataset_copy
    meta = root / "scenes/scene_0160/realsense/meta"
    scipy.io.savemat(meta / "0000.mat", {"poses": np.zeros((3, 4, 2)), "cls_indexes": [[1]]})
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.raises(U6DError, match=r"0000\.mat: 'poses' has shape \(3, 4, 2\)"):
        ds.gt(next(ds.frames()))
    pose = np.concatenate([np.eye(3), [[0], [0], [0.5]]], axis=1)[:, :, None]
    scipy.io.savemat(meta / "0000.mat", {"poses": pose, "cls_indexes": [[9]]})
    with pytest.raises(U6DError, match=r"object 8.*object_id_list\.txt does not"):
        ds.gt(next(ds.frames()))
    scipy.io.savemat(meta / "0000.mat", {"poses": pose * [[[2]]], "cls_indexes": [[1]]})
    with pytest.raises(U6DError, match="not a rotation matrix"):
        ds.gt(next(ds.frames()))
    scipy.io.savemat(meta / "0000.mat", {"poses": pose, "cls_indexes": [[1]], "factor_depth": 10})
    with pytest.raises(U6DError, match="factor_depth is 10"):
        ds.gt(next(ds.frames()))


def test_object_without_model(dataset_copy, tmp_path):
    root, _ = dataset_copy
    (root / "models/001/nontextured.ply").unlink()
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.raises(
        U6DError, match=r"models/001 \(object 1\): object has no model.*models\.zip"
    ):
        ds.objects()


def test_mm_translations_detected(dataset_copy, tmp_path):
    root, _ = dataset_copy
    meta = root / "scenes/scene_0160/realsense/meta"
    for p in meta.iterdir():
        d = scipy.io.loadmat(p)
        d["poses"][:, 3, :] *= 1000.0  # someone "converted" the translations to mm
        scipy.io.savemat(p, {k: v for k, v in d.items() if not k.startswith("__")})
    ds = GraspNetDataset(root, scenes=[160], check_annotations=False)
    with pytest.raises(U6DError, match=r"median GT distance .* translations look like mm"):
        build_bundle(ds, tmp_path / "mm.u6d", assume_asymmetric=True, n_points=100)
    assert not (tmp_path / "mm.u6d").exists()


def test_mm_model_detected(dataset_copy, tmp_path):
    import trimesh

    root, _ = dataset_copy
    p = root / "models/000/nontextured.ply"
    m = trimesh.load(p, process=False)
    m.apply_scale(1000.0)  # a model exported in mm
    p.write_bytes(trimesh.exchange.ply.export_ply(m))
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.raises(U6DError, match=r"object 0.*diameter is .* looks like mm read as m"):
        build_bundle(ds, tmp_path / "mm.u6d", assume_asymmetric=True, n_points=100)


def test_missing_camK_falls_back_with_warning(dataset_copy, tmp_path):
    root, _ = dataset_copy
    (root / "scenes/scene_0160/kinect/camK.npy").unlink()
    ds = GraspNetDataset(root, scenes=[160], camera="kinect")
    with pytest.warns(U6DWarning, match="camK.npy: missing; using GraspNet's nominal kinect"):
        f = next(ds.frames())
    assert f.K[0, 0] == pytest.approx(631.55)
