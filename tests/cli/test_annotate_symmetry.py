"""The u6d-annotate-symmetry command: outputs, formats, batch mode and bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from tests.symmetry.annotate.shapes import labelled_cylinder, perturb
from u6d_bench.cli.annotate import main
from u6d_bench.symmetry import SymmetrySpec
from u6d_bench.symmetry.annotate import Options, annotate_mesh

DATA = Path(__file__).resolve().parents[1] / "data" / "symmetry"
FAST = ["--time-budget", "60"]


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshes")
    box = trimesh.creation.box((0.06, 0.04, 0.02))  # axis-aligned, centred: D2 on xyz
    box.export(d / "box.stl")
    noisy, _, _ = perturb(trimesh.creation.cylinder(0.03, 0.1, sections=32), 2, max_edge_rel=0.03)
    noisy.apply_scale(1000.0)  # millimetres
    noisy.export(d / "cyl_mm.ply")
    return d


def test_summary_yaml_and_plot(files, tmp_path):
    out, png = tmp_path / "box.yaml", tmp_path / "axes.png"
    r = run(files / "box.stl", "-o", out, "--plot", png, *FAST)
    assert r.exit_code == 0, r.output
    assert "D2 (case 2: finite group, |G| = 4)" in r.output
    assert "assumed m" in r.output and "time" in r.output
    spec = SymmetrySpec.from_yaml(out)
    assert spec.group_name == "D2" and len(spec.R) == 4
    assert png.stat().st_size > 10_000


def test_authors_format(files, tmp_path):
    out = tmp_path / "box.json"
    r = run(files / "box.stl", "--format", "authors", "-o", out, *FAST)
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text()) == {"x": 2, "y": 2, "z": 2}
    # A moved cylinder's axis is not a model axis: the format cannot say it.
    r = run(files / "cyl_mm.ply", "--format", "authors", "-o", tmp_path / "c.json", *FAST)
    assert r.exit_code == 2
    assert r.output.count("\n") <= 2 and "authors' x/y/z format" in r.output
    assert "Traceback" not in r.output


def test_bop_json_and_units(files, tmp_path):
    r = run(files / "cyl_mm.ply", "--format", "bop", "-o", "-", "--json", *FAST)
    assert r.exit_code == 0, r.output
    # -o -: stdout is the spec alone (valid JSON); the --json summary goes to stderr.
    entry = json.loads(r.stdout)
    doc = json.loads(r.stderr)
    assert doc["units"] == "mm" and "assumed mm" in doc["units_note"]
    assert doc["geometric"]["group"] == "D-inf"
    assert 100 < doc["diameter_m"] * 1000 < 120
    assert len(entry["symmetries_continuous"]) == 1 and len(entry["symmetries_discrete"]) == 1
    assert SymmetrySpec.from_bop(entry).group_name == "D-inf"
    # --units overrides the detection (the result is a 0.1 km object, still D-inf).
    r = run(files / "cyl_mm.ply", "--units", "m", "--json", *FAST)
    assert json.loads(r.stdout)["units_note"].startswith("units m (given)")
    assert "likely in millimetres" in r.stderr  # ... but implausible, and said so


def test_bop_to_stdout_is_valid_json_with_human_summary(files):
    r = run(files / "cyl_mm.ply", "--format", "bop", "-o", "-", *FAST)
    assert r.exit_code == 0, r.output
    entry = json.loads(r.stdout)
    assert SymmetrySpec.from_bop(entry).group_name == "D-inf"
    assert "D-inf (case 3" in r.stderr and "units:" in r.stderr


def test_headline_is_the_group_written(tmp_path):
    # A DOPE-style cylinder: D-inf in shape, but a label off mid-height leaves C1.
    mesh, _, _ = labelled_cylinder("high")
    mesh.export(tmp_path / "can.ply")
    out = tmp_path / "can.yaml"
    r = run(tmp_path / "can.ply", "-o", out, *FAST)
    assert r.exit_code == 0, r.output
    first, second = r.stdout.splitlines()[:2]
    assert first.startswith("can.ply: C1 (case 1") and "written (appearance" in first
    assert second.startswith("  shape alone: D-inf (case 3")
    assert SymmetrySpec.from_yaml(out).group_name == "C1"
    # Without colour the shape's group is both the headline and the one written.
    r = run(tmp_path / "can.ply", "--texture", "off", "-o", out, *FAST)
    assert r.stdout.splitlines()[0].startswith("can.ply: D-inf (case 3")
    assert "written (shape only)" in r.stdout.splitlines()[0]
    assert SymmetrySpec.from_yaml(out).group_name == "D-inf"


def test_time_budget_marks_partial(files):
    r = run(files / "cyl_mm.ply", "--time-budget", "0.001", "--json")
    assert r.exit_code == 0
    doc = json.loads(r.output.split("\nwarning")[0])
    assert doc["complete"] is False
    assert "time budget" in doc["geometric"]["note"]


def test_batch_bop_folder(tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    for i, mesh in (
        (1, trimesh.creation.box((60, 40, 20))),
        (2, trimesh.creation.icosphere(2, 30)),
    ):
        mesh.export(models / f"obj_{i:06d}.ply")
    (models / "models_info.json").write_text(json.dumps({"1": {"diameter": 74.8, "min_x": -30}}))
    out = tmp_path / "specs"
    r = run(models, "-o", out, *FAST)
    assert r.exit_code == 0, r.output
    assert (out / "01_obj_000001.yaml").is_file() and (out / "02_obj_000002.yaml").is_file()
    info = json.loads((out / "models_info.json").read_text())
    assert info["1"]["diameter"] == 74.8  # kept from the input
    assert len(info["1"]["symmetries_discrete"]) == 3
    assert SymmetrySpec.from_bop(info["2"]).case == 4  # the sphere extension field
    assert "diameter" in info["2"]


def test_batch_object_folders_and_names(tmp_path):
    root = tmp_path / "ycb"
    for name in ("002_can", "003_box"):
        (root / name).mkdir(parents=True)
    trimesh.creation.cylinder(0.03, 0.1, sections=48).export(root / "002_can" / "textured.obj")
    trimesh.creation.box((0.06, 0.04, 0.02)).export(root / "003_box" / "textured.obj")
    names = tmp_path / "names.yaml"
    names.write_text("2: cracker\n")
    r = run(root, "-o", tmp_path / "out", "--names", names, *FAST)
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "01_002_can.yaml",
        "02_cracker.yaml",
        "models_info.json",
    ]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d / "missing.obj", "file not found"),
        (lambda d: _write(d / "notes.obj", "hello, I am not a mesh\n"), ""),
        (lambda d: _write(d / "junk.ply", "ply\nformat binary\ngarbage"), "cannot read"),
        (lambda d: _cloud(d / "cloud.ply"), "point cloud"),
        (lambda d: _flat(d / "flat.stl"), "zero surface area"),
    ],
)
def test_bad_input_one_line_error(tmp_path, make, message):
    r = run(make(tmp_path), *FAST)
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert message in lines[0] and "Traceback" not in r.output


def test_batch_needs_output(tmp_path):
    trimesh.creation.box().export(tmp_path / "a.stl")
    r = run(tmp_path)
    assert r.exit_code == 2 and "needs -o DIR" in r.output


def test_huge_mesh_is_subsampled_with_warning():
    mesh = trimesh.creation.box((0.06, 0.04, 0.02))
    mesh = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, 0.004))
    with pytest.warns(UserWarning, match="using a random 2000 of them"):
        a = annotate_mesh(mesh, Options(max_faces=2000, n_reference=15_000, n_probes=1_000))
    assert a.notes and a.spec.group_name == "D2"


def test_lmo_file_summary():
    r = run(DATA / "lmo_obj_000011_glue_decimated.ply", "--tol-rel", "0.04", *FAST)
    assert r.exit_code == 0, r.output
    first, second = r.output.splitlines()[:2]
    assert ": C2 (case 2" in first
    assert "written (appearance, vertex colours); residual 2." in first
    assert "vs tolerance 4% (margin 1." in first  # the margin is in the headline
    assert second == "  shape alone: the same group"
    assert "  tolerance 4% of the diameter" in r.output and "--tol-rel given" in r.output


def _write(path, text):
    path.write_text(text)
    return path


def _cloud(path):
    trimesh.PointCloud(np.random.default_rng(0).normal(size=(100, 3))).export(path)
    return path


def _flat(path):
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0.0]])
    trimesh.Trimesh(v, [[0, 1, 2], [1, 2, 3]], process=False).export(path)
    return path
