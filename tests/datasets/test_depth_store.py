"""Depth for VSD in a bundle (``build --with-depth``) and from a tree (``--data``)."""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest
from click.testing import CliRunner

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.bundle import load_bundle, verify_bundle
from u6d_bench.datasets.depth_store import INDEX, BundleDepth, TreeDepth, open_depth
from u6d_bench.datasets.images import read_depth_m
from u6d_bench.errors import U6DError

#: A noisy synthetic scene with depth; its bundle keeps the depth (tests/conftest.py).
DATASET_TREE = "synth-depth"


@pytest.fixture(scope="module")
def bundles(dataset_tree, dataset_bundle, tmp_path_factory):
    """The tree's bundle with depth (the default: the tree has depth) and one without."""
    out = tmp_path_factory.mktemp("bundles")
    without = build_bundle(open_dataset("synthetic", dataset_tree.root), out / "n.u6d",
                           n_points=100, with_depth=False)
    return dataset_bundle, without


def test_bundle_depth_equals_the_tree(dataset_tree, bundles):
    b, _ = bundles
    assert INDEX in b.manifest["members"]
    src = open_depth(b)
    assert isinstance(src, BundleDepth) and src.dataset == "syn"
    tree_src = TreeDepth(dataset_tree.root)
    ds = open_dataset("synthetic", dataset_tree.root)
    frames = list(ds.frames())
    gt_images = set(zip(b.gt.scene_id.tolist(), b.gt.im_id.tolist()))
    assert len(src._images) == len(gt_images)  # only images with GT
    for fr in frames:
        ref = read_depth_m(fr).astype(np.float64)
        got = src.depth_m(fr.scene_id, fr.im_id)
        assert got.shape == (fr.height, fr.width) and (got > 0).mean() > 0.5
        assert np.abs(got - ref).max() < 1e-6  # read_depth_m is float32
        assert np.array_equal(got, tree_src.depth_m(fr.scene_id, fr.im_id))
    for oid in b.objects:
        V, F = src.mesh(oid)
        Vt, Ft = tree_src.mesh(oid)
        assert np.array_equal(V, Vt) and np.array_equal(F, Ft) and len(F) > 10
        mesh = b.objects[oid].load_mesh() if b.objects[oid].mesh_path.is_absolute() else None
        if mesh is not None:
            assert np.allclose(V, mesh.vertices)


def test_same_bytes_twice(dataset_tree, bundles, tmp_path):
    b, _ = bundles
    again = build_bundle(open_dataset("synthetic", dataset_tree.root), tmp_path / "d.u6d",
                         n_points=100)
    assert again.sha256 == b.sha256


def test_without_depth_the_error_names_both_fixes(bundles):
    _, b = bundles
    assert INDEX not in b.manifest["members"]
    with pytest.raises(U6DError) as e:
        open_depth(b)
    assert "--with-depth" in e.value.hint and "--data" in e.value.hint


def test_eval_bop19_without_depth_fails_before_scoring(dataset_tree, bundles, tmp_path):
    from u6d_bench.cli.eval import main

    _, b = bundles
    csv = tmp_path / "r.csv"
    fr = next(iter(open_dataset("synthetic", dataset_tree.root).frames()))
    g = np.flatnonzero((b.gt.scene_id == fr.scene_id) & (b.gt.im_id == fr.im_id))[0]
    R = " ".join(f"{x:.9f}" for x in b.gt.R[g].ravel())
    t = " ".join(f"{x * 1000:.4f}" for x in b.gt.t_m[g])
    csv.write_text(f"scene_id,im_id,obj_id,score,R,t,time\n{fr.scene_id},{fr.im_id},"
                   f"{b.gt.obj_id[g]},1.0,{R},{t},0.1\n")
    res = CliRunner().invoke(main, [str(csv), "--bundle", str(b.path), "--bop19", "-q",
                                    "--no-plots", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert "--with-depth" in res.output and "--data" in res.output
    ok = CliRunner().invoke(main, [str(csv), "--bundle", str(b.path), "--bop19", "--json",
                                   "--no-plots", "--out", str(tmp_path / "o2"), "--data",
                                   str(dataset_tree.root)])
    assert ok.exit_code == 0, ok.output
    assert '"bop19_average_recall_vsd"' in ok.output


def test_tampered_depth_is_caught_when_read(bundles, tmp_path):
    b, _ = bundles
    bad = tmp_path / "bad.u6d"
    name = next(n for n in b.manifest["members"] if n.startswith("vsd/depth/"))
    with zipfile.ZipFile(b.path) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == name:
                data = data[:-2] + b"\x00\x01"
            dst.writestr(info, data)
    loaded = load_bundle(bad)  # depth is verified lazily: the tables still load
    s, i = (int(x) for x in name.rsplit("/", 1)[1][:-4].split("_"))
    with pytest.raises(U6DError, match="checksum"):
        open_depth(loaded).depth_m(s, i)
    with pytest.raises(U6DError, match="checksum"):
        verify_bundle(bad)  # the full check still reads everything


def test_missing_depth_png_is_named(dataset_tree, tmp_path):
    copy = tmp_path / "syn"
    shutil.copytree(dataset_tree.root, copy)
    victim = sorted((copy / "test").glob("*/depth/*.png"))[0]
    victim.unlink()
    with pytest.raises(U6DError, match="depth image not found"):
        build_bundle(open_dataset("synthetic", copy), tmp_path / "x.u6d", n_points=50,
                     with_depth=True)
