"""u6d-predict: result files, resuming after a crash or a kill, workers, Dask, --list."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from u6d_bench.cli.predict import main as predict
from u6d_bench.results import validate_file

from ._scenes import write_bop_tree

FAST = ["-O", "n_starts=4", "-O", "coarse_iterations=4", "-O", "fine_iterations=4"]


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle

    root = tmp_path_factory.mktemp("bop") / "blobs"
    write_bop_tree(root, n_images=3)
    bundle = build_bundle(open_dataset("bop", root), root.parent / "blobs.u6d")
    return root, bundle


def _run(bench, out, *extra, ok=True):
    root, bundle = bench
    args = [
        "--method",
        "dbscan-icp",
        "--dataset",
        "bop",
        "--data",
        str(root),
        "--bundle",
        str(bundle.path),
        "-o",
        str(out),
        "--no-progress",
        *FAST,
        *extra,
    ]
    res = CliRunner().invoke(predict, args)
    if ok:
        assert res.exit_code == 0, res.output
    return res


def _rows(path):
    """Data rows without the time column (which differs between runs)."""
    lines = path.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    return [line.rsplit(",", 1)[0] for line in lines[1:]]


@pytest.fixture(scope="module")
def reference(bench, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.csv"
    _run(bench, out)
    return out


def test_writes_a_valid_result_file(bench, reference):
    _, bundle = bench
    report = validate_file(reference, bundle=bundle)
    assert report.ok, report.format()
    t = report.table
    assert len(t) == 6 and sorted(set(t.obj_id.tolist())) == [1, 2]
    for im in range(3):
        times = set(t.time_s[t.im_id == im].tolist())
        assert len(times) == 1 and times.pop() > 0  # one time per image, measured


def test_resumes_after_a_crash_mid_image(bench, reference, tmp_path):
    out = tmp_path / "r.csv"
    _run(bench, out, "--limit", "1")
    assert len(_rows(out)) == 2
    with open(out, "a") as f:  # a crash while writing image 2: a row and a half
        f.write("1,1,1,0.5,1 0 0 0 1 0 0 0 1,0 0 600,0.1\n1,1,2,0.4,1 0 0")
    res = _run(bench, out)
    assert "1 already done" in res.output
    assert _rows(out) == _rows(reference)
    assert _run(bench, out).output.count("0 frames") == 1  # nothing left to do


def test_refuses_other_options_unless_overwrite(bench, reference, tmp_path):
    out = tmp_path / "r.csv"
    _run(bench, out, "--limit", "1")
    res = _run(bench, out, "-O", "voxel_m=0.006", ok=False)
    assert res.exit_code == 2 and "other settings (options differ" in res.output
    # Only the option that differs is named, not the whole options dict.
    assert "options.voxel_m: was 0.005, now 0.006" in res.output
    assert "n_starts" not in res.output and "plane_iterations" not in res.output
    res = _run(bench, out, "--seed", "2", ok=False)
    assert res.exit_code == 2 and "seed" in res.output
    _run(bench, out, "--overwrite")
    assert _rows(out) == _rows(reference)


def test_ctrl_c_says_what_is_saved_and_how_to_resume(bench, reference, tmp_path, monkeypatch):
    import shlex

    import u6d_bench.baselines.runner as runner

    calls = []
    real = runner._fsync

    def interrupt_on_second_image(path):
        calls.append(path)
        if len(calls) == 2:  # image 2's rows are written but not yet recorded
            raise KeyboardInterrupt
        real(path)

    monkeypatch.setattr(runner, "_fsync", interrupt_on_second_image)
    out = tmp_path / "c.csv"
    res = _run(bench, out, "--overwrite", ok=False)
    assert res.exit_code == 130, res.output
    assert "interrupted: 1 of 3 images are saved in" in res.output
    line = next(x for x in res.output.splitlines() if x.startswith("resume with:"))
    cmd = shlex.split(line.removeprefix("resume with:"))
    assert cmd[0] == "u6d-predict" and "--overwrite" not in cmd and str(out) in cmd
    monkeypatch.setattr(runner, "_fsync", real)
    again = CliRunner().invoke(predict, cmd[1:])
    assert again.exit_code == 0, again.output
    assert "1 already done" in again.output
    assert _rows(out) == _rows(reference)


def test_progress_lines_outside_a_terminal(bench, tmp_path):
    res = _run(bench, tmp_path / "p.csv", "--progress")  # CliRunner's stderr is no tty
    lines = [x for x in res.output.splitlines() if x.startswith("frames ")]
    assert lines[-1].startswith("frames 3/3 (100 %), ") and "frames/s" in lines[-1]
    assert "ETA 0 s" in lines[-1]


def test_line_progress_every_n_frames_or_seconds():
    from u6d_bench.cli.predict import LineProgress

    now = [0.0]
    said = []
    with LineProgress(100, said.append, every=10, seconds=30, clock=lambda: now[0]) as p:
        p.resumed(20)
        for _ in range(9):  # 9 frames at 2 s: below both limits
            now[0] += 2.0
            p.update(1)
        assert said == ["frames 20/100: 20 already done, resuming"]
        now[0] += 2.0
        p.update(1)  # the 10th frame since the last line
        assert said[-1] == "frames 30/100 (30 %), 0.5 frames/s, elapsed 20 s, ETA 2 min 20 s"
        now[0] += 31.0  # a slow frame: the time limit prints
        p.update(1)
        assert said[-1].startswith("frames 31/100 (31 %)")
        now[0] += 1.0
        p.update(1)
    assert said[-1].startswith("frames 32/100 (32 %)")  # the last state on exit
    assert len(said) == 4


def test_refuses_a_foreign_file(bench, tmp_path):
    out = tmp_path / "mine.csv"
    out.write_text("my own notes\n")
    res = _run(bench, out, ok=False)
    assert res.exit_code == 2 and "not written by u6d-predict" in res.output
    assert out.read_text() == "my own notes\n"


def test_local_workers_give_the_same_file(bench, reference, tmp_path):
    out = tmp_path / "w.csv"
    _run(bench, out, "--workers", "2")
    assert _rows(out) == _rows(reference)


def test_dask_cluster_gives_the_same_file(bench, reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        out = tmp_path / "d.csv"
        _run(bench, out, "--scheduler", cluster.scheduler_address)
    assert _rows(out) == _rows(reference)


def test_resumes_after_a_kill(bench, reference, tmp_path):
    root, bundle = bench
    out = tmp_path / "k.csv"
    cmd = [
        sys.executable,
        "-m",
        "u6d_bench.cli.predict",
        "--method",
        "dbscan-icp",
        "--dataset",
        "bop",
        "--data",
        str(root),
        "--bundle",
        str(bundle.path),
        "-o",
        str(out),
        "--no-progress",
        *FAST,
    ]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    prog = out.with_name(out.name + ".progress")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if prog.exists() and len(prog.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(prog.read_text().splitlines()) - 1
    assert done >= 1, proc.stderr.read().decode()[-2000:]
    res = _run(bench, out)
    assert f"{done} already done" in res.output
    assert _rows(out) == _rows(reference)
    recs = [json.loads(x) for x in prog.read_text().splitlines()[1:]]
    assert [r["im_id"] for r in recs] == [0, 1, 2]


def test_list_shows_methods_and_extras():
    res = CliRunner().invoke(predict, ["--list"])
    assert res.exit_code == 0, res.output
    lines = {ln.split()[0]: ln for ln in res.output.splitlines()[1:]}
    assert "ready" in lines["dbscan-icp"]
    assert "baselines" in lines["fpfh-ransac"]


def test_missing_arguments_are_named(bench, tmp_path):
    res = CliRunner().invoke(predict, ["--method", "dbscan-icp", "-o", str(tmp_path / "x.csv")])
    assert res.exit_code == 2 and "--data" in res.output and "--split" in res.output


def test_registered_split_with_masks_on_a_synthetic_tree(tmp_path):
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.bundle import register_bundle
    from u6d_bench.datasets.synth import make_synthetic

    tree = make_synthetic(tmp_path / "synth", scenes=1, frames=1, seed=3)
    bundle = build_bundle(open_dataset("synthetic", tree), tmp_path / "s.u6d")
    register_bundle(bundle.path, data_dir=tmp_path / "data")
    out = tmp_path / "m.csv"
    args = [
        "--method",
        "dbscan-icp",
        "--data",
        str(tree),
        "--split",
        bundle.split,
        "--data-dir",
        str(tmp_path / "data"),
        "-o",
        str(out),
        "--masks",
        "-O",
        "use_masks=true",
        "--no-progress",
        *FAST,
    ]
    res = CliRunner().invoke(predict, args)
    assert res.exit_code == 0, res.output
    report = validate_file(out, bundle=bundle)
    assert report.ok, report.format()
    assert len(report.table) >= 1
    assert json.loads(out.with_name("m.csv.progress").read_text().splitlines()[0])["run"]["masks"]
    # a dataset kind that is not the bundle's is refused with the fix
    res = CliRunner().invoke(predict, args[:2] + ["--dataset", "ycbv"] + args[2:])
    assert res.exit_code == 2 and "use --dataset synthetic" in res.output


def test_graspnet_layout_subset_bundle_with_label_masks(tmp_path):
    """A GraspNet tree (the datasets tests' generator) built as a one-scene subset."""
    import importlib.util
    from pathlib import Path

    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle

    path = Path(__file__).resolve().parents[1] / "datasets" / "_dataset_trees.py"
    spec = importlib.util.spec_from_file_location("_u6d_dataset_trees", path)
    trees = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(trees)
    root = tmp_path / "graspnet"
    trees.make_graspnet(
        root, scenes=(160,), n_frames=2, objects=(0, 1), cameras=("realsense",), images=True
    )  # images of frame 0 only
    ds = open_dataset("graspnet", root, split="novel", camera="realsense", scenes=[160])
    bundle = build_bundle(ds, tmp_path / "novel.u6d", assume_asymmetric=True)
    out = tmp_path / "g.csv"
    res = CliRunner().invoke(
        predict,
        [
            "--method",
            "dbscan-icp",
            "--dataset",
            "graspnet",
            "--data",
            str(root),
            "--bundle",
            str(bundle.path),
            "-o",
            str(out),
            "--limit",
            "1",
            "--masks",
            "-O",
            "use_masks=true",
            "--no-progress",
            *FAST,
        ],
    )
    assert res.exit_code == 0, res.output
    assert validate_file(out, bundle=bundle).ok
    assert "1 frames" in res.output
