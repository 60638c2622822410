"""Image readers and the build / info / verify / register commands."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from click.testing import CliRunner

from tests.datasets._dataset_trees import make_bop, make_graspnet
from u6d_bench.cli.bench import main
from u6d_bench.datasets.bop import BopDataset
from u6d_bench.datasets.graspnet import GraspNetDataset
from u6d_bench.datasets.images import read_depth_m, read_label, read_mask, read_rgb
from u6d_bench.errors import U6DError


@pytest.fixture(scope="module")
def gn(tmp_path_factory):
    root = tmp_path_factory.mktemp("gn")
    make_graspnet(root, scenes=(160,), n_frames=2, cameras=("realsense",), images=True)
    return root


def test_graspnet_images(gn):
    ds = GraspNetDataset(gn, scenes=[160])
    f0, f1 = list(ds.frames())
    rgb = read_rgb(f0)
    assert rgb.shape == (720, 1280, 3) and rgb.dtype == np.uint8 and rgb[5, 5, 0] == 90
    d = read_depth_m(f0)
    assert d.dtype == np.float32 and d[100, 100] == pytest.approx(0.8) and d[0, 0] == 0
    assert read_label(f0).max() == 1
    m = read_mask(f0, obj_id=0)  # GraspNet label = obj_id + 1
    assert m.sum() == 100 * 200 and not read_mask(f0, obj_id=1).any()
    assert ds.mask(f0, 0).sum() == 100 * 200 and not ds.mask(f0, 1).any()
    with pytest.raises(U6DError, match=r"rgb/0001\.png: colour image not found"):
        read_rgb(f1)
    (f1.rgb_path).write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    with pytest.raises(U6DError, match=r"0001\.png: cannot read colour image"):
        read_rgb(f1)


def test_bop_images_and_masks(tmp_path):
    from _dataset_trees import write_png

    make_bop(tmp_path / "ds", scenes=(1,), n_images=1, images=True, targets=True)
    f = next(BopDataset(tmp_path / "ds", targets=False).frames())
    assert read_rgb(f)[0, 0, 0] == 7
    assert read_depth_m(f)[0, 0] == pytest.approx(0.9)  # 9000 x 0.1 mm
    assert read_mask(f, instance=1).sum() == 200
    with pytest.raises(U6DError, match="per instance"):
        read_mask(f, obj_id=1)
    # with BOP19 targets only object 3 (scene_gt index 2) of image 0 remains: the loader
    # maps gt() positions to scene_gt indices for the mask file names
    m = np.zeros((480, 640), np.uint8)
    m[:3, :5] = 255
    write_png(f.mask_path / "000000_000002.png", m)
    ds = BopDataset(tmp_path / "ds")
    f = next(ds.frames())
    assert [g.obj_id for g in ds.gt(f)] == [3]
    assert ds.mask(f, 0).sum() == 15
    full = BopDataset(tmp_path / "ds", targets=False)
    assert full.mask(f, 1).sum() == 200 and full.mask(f, 2).sum() == 15


# ---------------------------------------------------------------------- CLI
def _run(*args, env=None):
    return CliRunner().invoke(main, list(map(str, args)), env=env)


def test_cli_build_info_verify_register(gn, tmp_path):
    out = tmp_path / "novel.u6d"
    r = _run(
        "build",
        "graspnet",
        gn,
        "--split",
        "novel",
        "--scenes",
        "160",
        "-o",
        out,
        "--assume-asymmetric",
        "--points",
        300,
    )
    assert r.exit_code == 0, r.output
    assert "split 'novel', 2 images, 4 GT instances, 2 objects" in r.output
    man = json.loads(zipfile.ZipFile(out).read("provenance.json"))  # outside the bundle's id
    assert man["command"] == (
        f"u6d-bench build graspnet {gn} --split novel -o {out} --points 300 "
        "--assume-asymmetric --scenes 160"
    )
    first = out.read_bytes()
    assert (
        _run(
            "build",
            "graspnet",
            gn,
            "--split",
            "novel",
            "--scenes",
            "160",
            "-o",
            out,
            "--assume-asymmetric",
            "--points",
            300,
        ).exit_code
        == 0
    )
    assert out.read_bytes() == first  # deterministic through the CLI too

    r = _run("info", out)
    assert r.exit_code == 0, r.output
    assert "split                        novel" in r.output and "source_split" in r.output
    assert "2 images in 1 scenes, 4 GT instances, 2 objects" in r.output
    assert "assumed asymmetric" in r.output
    r = _run("info", out, "--json")
    doc = json.loads(r.output)
    assert doc["counts"]["gt_instances"] == 4 and doc["manifest"]["camera"] == "realsense"

    r = _run("verify", out)
    assert r.exit_code == 0 and "ok" in r.output and "members verified" in r.output

    data = tmp_path / "data"
    r = _run("register", out, env={"U6D_DATA": str(data)})
    assert r.exit_code == 0, r.output
    assert (data / "bundles" / "novel.u6d").read_bytes() == first
    r = _run("register", "--list", env={"U6D_DATA": str(data)})
    assert "novel" in r.output
    # info / verify accept a registered split name
    r = _run("info", "novel", env={"U6D_DATA": str(data)})
    assert r.exit_code == 0 and str(data / "bundles" / "novel.u6d") in r.output
    r = _run("verify", "novel", env={"U6D_DATA": str(data)})
    assert r.exit_code == 0 and "ok" in r.output
    r = _run("info", "seen", env={"U6D_DATA": str(data)})
    assert r.exit_code == 2 and "registered: novel" in r.output
    # build --register in one go, under another name
    r = _run(
        "build",
        "graspnet",
        gn,
        "--scenes",
        "160",
        "-o",
        tmp_path / "b.u6d",
        "--assume-asymmetric",
        "--points",
        50,
        "--name",
        "mini",
        "--register",
        env={"U6D_DATA": str(data)},
    )
    assert r.exit_code == 0, r.output
    assert (data / "bundles" / "mini.u6d").read_bytes() == (tmp_path / "b.u6d").read_bytes()


def test_cli_errors_are_one_line(gn, tmp_path):
    r = _run("build", "graspnet", gn, "--split", "novel", "-o", tmp_path / "x.u6d")
    assert r.exit_code == 2
    assert r.output.startswith("error: ") and "--scenes" in r.output
    assert "Traceback" not in r.output
    r = _run(
        "build", "graspnet", gn, "--split", "novel", "--scenes", "160", "-o", tmp_path / "x.u6d"
    )
    assert r.exit_code == 2 and "no symmetry spec for objects [0, 1]" in r.output
    assert "--assume-asymmetric" in r.output
    assert not (tmp_path / "x.u6d").exists()
    r = _run("build", "graspnet", tmp_path / "missing", "-o", tmp_path / "x.u6d")
    assert r.exit_code == 2 and "dataset folder not found" in r.output
    r = _run("build", "graspnet", gn, "--scenes", "16x", "-o", tmp_path / "x.u6d")
    assert r.exit_code == 2 and "cannot read '16x'" in r.output


def test_cli_verify_detects_tampering(gn, tmp_path):
    out = tmp_path / "n.u6d"
    assert (
        _run(
            "build",
            "graspnet",
            gn,
            "--scenes",
            "160",
            "-o",
            out,
            "--assume-asymmetric",
            "--points",
            50,
        ).exit_code
        == 0
    )
    bad = tmp_path / "bad.u6d"
    with zipfile.ZipFile(out) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "gt/R.npy":
                data = data[:-8] + np.float64(0.5).tobytes()
            zout.writestr(info, data)
    r = _run("verify", out, bad)
    assert r.exit_code == 2
    assert "ok  " in r.output and "error: " in r.output and "gt/R.npy" in r.output
    r = _run("info", bad)
    assert r.exit_code == 2 and "checksum" in r.output
    r = _run("register", bad, "--data-dir", tmp_path / "d")
    assert r.exit_code == 2 and not (tmp_path / "d" / "bundles" / "novel.u6d").exists()
