"""`u6d-bench build / info / verify / register` on a GraspNet tree with images."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from click.testing import CliRunner

from u6d_bench.cli.bench import main

#: Private $U6D_DATA and spec folders, as in tests/datasets/ (tests/conftest.py).
pytestmark = pytest.mark.usefixtures("hermetic_specs")

#: GraspNet scene 160, two frames, realsense, images of frame 0 (tests/conftest.py).
DATASET_TREE = "graspnet-images"


def _run(*args, env=None):
    return CliRunner().invoke(main, list(map(str, args)), env=env)


def test_cli_build_info_verify_register(dataset_tree, tmp_path):
    gn = dataset_tree.root
    out = tmp_path / "novel.u6d"
    build = ("build", "graspnet", gn, "--split", "novel", "--scenes", "160", "-o", out,
             "--assume-asymmetric", "--points", 300)
    r = _run(*build)
    assert r.exit_code == 0, r.output
    assert "split 'novel', 2 images, 4 GT instances, 2 objects" in r.output
    man = json.loads(zipfile.ZipFile(out).read("provenance.json"))  # outside the bundle's id
    assert man["command"] == (
        f"u6d-bench build graspnet {gn} --split novel -o {out} --points 300 "
        "--assume-asymmetric --scenes 160"
    )
    first = out.read_bytes()
    assert _run(*build).exit_code == 0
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


def test_cli_errors_are_one_line(dataset_tree, tmp_path):
    gn = dataset_tree.root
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


def test_cli_verify_detects_tampering(dataset_tree, tmp_path):
    gn = dataset_tree.root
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
