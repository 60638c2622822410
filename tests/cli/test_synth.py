"""`u6d-bench synth`: runs, and reports bad input as one line with exit code 2."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from u6d_bench.cli.bench import main


def test_synth_writes_a_tree(tmp_path):
    out = tmp_path / "tree"
    r = CliRunner().invoke(
        main,
        ["synth", "--seed", "5", "--objects", "train", "--camera", "kinect",
         "--scenes", "1", "--frames", "1", "-o", str(out)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output
    info = json.loads((out / "u6d_synth.json").read_text())
    assert (info["seed"], info["object_set"], info["camera"]) == (5, "train", "kinect")
    assert info["noise"]["kind"] == "tof"
    assert (out / "train/000000/depth/000000.png").is_file()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--preset", "huge"], "unknown preset"),
        (["--camera", "zed"], "unknown camera"),
        (["--objects", "seen"], "unknown object set"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, args, message):
    r = CliRunner().invoke(main, ["synth", *args, "-o", str(tmp_path / "x")])
    assert r.exit_code == 2
    assert r.output.startswith("error:") and message in r.output
    assert "Traceback" not in r.output


def test_unwritable_output(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = CliRunner().invoke(main, ["synth", "--scenes", "1", "-o", str(blocker / "sub")])
    assert r.exit_code == 2 and r.output.startswith("error:")


def test_help_names_the_options():
    r = CliRunner().invoke(main, ["synth", "--help"])
    assert r.exit_code == 0
    for opt in ("--preset", "--seed", "--objects", "--camera", "-o"):
        assert opt in r.output


def test_preset_help_is_read_from_the_presets():
    """The help once said clutter is 640x480 (it is 1280x720): it is now made from PRESETS."""
    from u6d_bench.cli.synth import _preset_help
    from u6d_bench.datasets.synth.presets import PRESETS

    text = _preset_help()
    for name, p in PRESETS.items():
        assert (f"{name} ({p.scenes} scenes x {p.frames} frames, {p.size[0]}x{p.size[1]}, "
                f"{p.objects[0]}-{p.objects[1]} objects") in text
    assert "clutter (20 scenes x 10 frames, 1280x720," in text
    assert "novel: 10 objects, so a clutter pile of novel objects holds 8-10" in text
