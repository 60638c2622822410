"""YCB-Video loader (original layout, metres) on a miniature tree."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import scipy.io

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.ycbv import YCBVDataset, camera_K
from u6d_bench.errors import U6DError

#: The miniature tree of these tests (tests/conftest.py: dataset_tree, dataset_copy).
DATASET_TREE = "ycbv"


def test_keyframes_and_gt(dataset_tree):
    root, truth = dataset_tree
    ds = open_dataset("ycbv", root)
    assert ds.split == "keyframe" and ds.name == "ycbv-keyframe"
    frames = list(ds.frames())
    assert [(f.scene_id, f.im_id) for f in frames] == [(48, 1), (48, 2), (59, 7)]
    f = frames[0]
    assert (f.width, f.height, f.depth_scale_mm) == (640, 480, 0.1)
    assert f.K[0, 0] == pytest.approx(1066.778) and f.K[1, 2] == pytest.approx(241.3109)
    assert f.rgb_path.as_posix().endswith("data/0048/000001-color.png")
    assert f.mask_path.name == "000001-label.png"
    for fr in frames:
        got = ds.gt(fr)
        want = truth[(fr.scene_id, fr.im_id)]
        assert [g.obj_id for g in got] == [2, 4]  # 1-based class indices
        for g, (_, R, t) in zip(got, want):
            assert np.allclose(g.R, R) and np.allclose(g.t_m, t)
    objs = ds.objects()
    assert objs[2].name == "003_cracker_box" and objs[2].units == "m"
    assert "ycbv-original" in ds.provenance()["model_frame"]


def test_second_camera_from_video_60(dataset_tree):
    root, _ = dataset_tree
    ds = YCBVDataset(root, split="train")
    K = {f.scene_id: f.K for f in ds.frames()}
    assert K[60][0, 0] == pytest.approx(1077.836) and K[48][0, 0] == pytest.approx(1066.778)
    assert np.array_equal(camera_K(59), K[59])
    with pytest.raises(U6DError, match="outside YCB-Video"):
        camera_K(92)


def test_build(dataset_tree, tmp_path):
    root, truth = dataset_tree
    b = build_bundle(YCBVDataset(root), tmp_path / "y.u6d", assume_asymmetric=True, n_points=200)
    assert b.split == "ycbv-keyframe" and sorted(b.objects) == [2, 4]
    assert b.names[4] == "005_tomato_soup_can"
    assert len(b.gt) == 6 and len(b.images) == 3
    assert "ycbv-original" in b.manifest["model_frame"]
    assert b.objects[4].diameter_m == pytest.approx(0.118, abs=0.01)


def test_bad_inputs(dataset_copy):
    root, _ = dataset_copy
    with pytest.raises(U6DError, match="unknown YCB-Video split 'test'"):
        YCBVDataset(root, split="test")
    with pytest.raises(U6DError, match="no camera choice"):
        YCBVDataset(root, camera="kinect")
    (root / "image_sets/keyframe.txt").write_text("0048/000001\n48-2\n")
    with pytest.raises(U6DError, match=r"keyframe\.txt:2: expected 'VIDEO/FRAME'"):
        YCBVDataset(root)
    (root / "image_sets/keyframe.txt").write_text("0048/000001\n")
    meta = root / "data/0048/000001-meta.mat"
    d = scipy.io.loadmat(meta)
    d["factor_depth"] = np.array([[1000]])
    scipy.io.savemat(meta, {k: v for k, v in d.items() if not k.startswith("__")})
    ds = YCBVDataset(root)
    with pytest.raises(U6DError, match=r"000001-meta\.mat: factor_depth is 1000"):
        ds.gt(next(ds.frames()))
    d["factor_depth"] = np.array([[10000]])
    d["cls_indexes"] = np.array([[2], [7]])
    scipy.io.savemat(meta, {k: v for k, v in d.items() if not k.startswith("__")})
    with pytest.raises(U6DError, match=r"object 7\): GT lists object 7, which has no model"):
        ds.gt(next(ds.frames()))
    meta.unlink()
    with pytest.raises(U6DError, match=r"000001-meta\.mat: metadata file not found"):
        ds.gt(next(ds.frames()))
    shutil.rmtree(root / "models")
    with pytest.raises(U6DError, match="models folder not found"):
        YCBVDataset(root).objects()


def test_points_xyz_needs_vertices(dataset_copy, tmp_path):
    import trimesh

    root, _ = dataset_copy
    for name in ("003_cracker_box", "005_tomato_soup_can"):
        d = root / "models" / name
        m = trimesh.load(d / "textured_simple.obj", force="mesh", process=False)
        np.savetxt(d / "points.xyz", m.vertices, fmt="%.6f")
        (d / "textured_simple.obj").unlink()
    ds = YCBVDataset(root)
    with pytest.raises(
        U6DError, match=r"points\.xyz \(object 2\): model is a point file.*--vertices"
    ):
        build_bundle(ds, tmp_path / "y.u6d", assume_asymmetric=True)
    b = build_bundle(ds, tmp_path / "y.u6d", assume_asymmetric=True, use_vertices=True)
    want = np.loadtxt(root / "models/003_cracker_box/points.xyz")
    assert np.array_equal(b.objects[2].points, want)
    assert b.manifest["points"] == "mesh vertices"
