"""Real scans at the default tolerance (issue 25 §5): ``auto`` takes YCB-Video meshes for
scans and uses 2.5 %, so the cans, boxes and clamps are not called C1; the summary says
which tolerance it used and why, how close the call was, what is missing, whose object."""

import shutil
from pathlib import Path

import pytest
import trimesh
from click.testing import CliRunner
from conftest import DATA

from u6d_bench.cli.annotate import main
from u6d_bench.errors import U6DError
from u6d_bench.symmetry import SymmetrySpec
from u6d_bench.symmetry.annotate import Options, annotate_file, annotate_mesh
from u6d_bench.symmetry.annotate import report as rp
from u6d_bench.symmetry.annotate.batch import object_name
from u6d_bench.symmetry.annotate.scan import mesh_kind

SPECS = Path(__file__).parents[3] / "symmetry_specs" / "ycbv"
#: mesh in tests/data/symmetry -> the reviewed spec of symmetry_specs/ycbv (made at 2.5 %)
SCANS = {
    "005_tomato_soup_can": "04_005_tomato_soup_can.yaml",
    "003_cracker_box": "02_003_cracker_box.yaml",
    "051_large_clamp": "19_051_large_clamp.yaml",
    "061_foam_brick": "21_061_foam_brick.yaml",
}
_cache: dict = {}


def annotated(name: str, tol_rel: float | str = "auto"):
    key = (name, tol_rel)
    if key not in _cache:
        _cache[key] = annotate_file(DATA / f"ycbv_{name}.ply", Options(tol_rel=tol_rel))
    return _cache[key]


def test_the_default_is_auto():
    assert Options().tol_rel == "auto"


@pytest.mark.parametrize("name", SCANS)
def test_ycbv_scans_are_not_c1_by_default(name):
    a = annotated(name)
    assert a.tol_rel == 0.025 and "looks scanned" in a.tol_note
    shipped = SymmetrySpec.from_yaml((SPECS / SCANS[name]).read_text())
    assert a.spec.group_name == shipped.group_name != "C1"
    assert a.spec.is_close(shipped, tol_m=0.01 * a.diameter_m, tol_rad=0.05)
    assert a.geometric.residual_m < a.tol_rel * a.diameter_m


def test_at_the_cad_tolerance_the_box_is_c1_and_the_headline_says_how_near():
    a = annotated("003_cracker_box", 0.01)
    assert a.spec.group_name == "C1" and a.tol_note == "given"
    first = rp.summary(a, Options(tol_rel=0.01)).splitlines()[0]
    # the three turns of the box hold to 1.7-2.1 % (docs/symmetry.md's table)
    assert "C1 (case 1" in first and "no symmetry within 1%; closest miss: C2 axis at 1." in first
    assert first.endswith("over)")


def test_cad_models_keep_the_cad_tolerance():
    box = trimesh.creation.box((0.06, 0.04, 0.02))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.002)
    assert len(v) > 1000  # dense, but its faces are exactly coplanar
    a = annotate_mesh(trimesh.Trimesh(v, f), Options(n_reference=8000, n_probes=600))
    assert a.tol_rel == 0.01 and "looks modelled" in a.tol_note
    assert a.spec.group_name == "D2"
    k = mesh_kind(v, f)
    assert not k.scan and k.coplanar > 0.9


def test_scan_evidence():
    m = trimesh.load(DATA / "ycbv_061_foam_brick.ply")
    k = mesh_kind(m.vertices, m.faces)
    assert k.scan and k.vertices > 8000 and k.coplanar < 0.05


def test_cli_headline_margin_folder_name_and_all_three_d2_axes(tmp_path):
    folder = tmp_path / "003_cracker_box"
    folder.mkdir()
    shutil.copy(DATA / "ycbv_003_cracker_box.ply", folder / "textured.ply")
    out = tmp_path / "spec.yaml"
    r = CliRunner().invoke(main, [str(folder / "textured.ply"), "-o", str(out)])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0].startswith("003_cracker_box/textured.ply: D2 (case 2")
    assert "written (shape only); residual 2." in lines[0]
    assert "vs tolerance 2.5% (margin 0." in lines[0]
    assert lines[2].startswith("  3 x C2 axes, worst residual 2.")
    assert all(lines[i].startswith("    [") and "residual" in lines[i] for i in (3, 4, 5))
    tol = next(x for x in lines if x.startswith("  tolerance"))
    assert tol.startswith("  tolerance 2.5% of the diameter (6.7") and "looks scanned" in tol
    text = out.read_text()
    assert SymmetrySpec.from_yaml(text).group_name == "D2"
    assert "object: {name: 003_cracker_box}" in text and "tol_rel: 0.025" in text


def test_cli_rejects_a_bad_tolerance():
    r = CliRunner().invoke(main, [str(DATA / "ycbv_061_foam_brick.ply"), "--tol-rel", "2%"])
    assert r.exit_code == 2 and "--tol-rel must be auto or a number" in r.output


@pytest.mark.parametrize("path, name", [
    ("a/002_master_chef_can/textured.obj", "002_master_chef_can"),
    ("g/006_mustard_bottle/google_16k/textured.obj", "006_mustard_bottle"),
    ("m/000/nontextured.ply", "000"),
    ("m/mug.ply", "mug"),
])
def test_object_name(path, name):
    assert object_name(Path("/data") / path) == name


def _obj_with_material(folder: Path, mtl: str | None) -> Path:
    """A box as an OBJ naming material.mtl; ``mtl`` its text (None: the file is absent)."""
    box = trimesh.creation.box((0.05, 0.03, 0.02))
    text = "mtllib material.mtl\nusemtl m\n" + "".join(
        f"v {x} {y} {z}\n" for x, y, z in box.vertices) + "".join(
        f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in box.faces)
    path = folder / "textured.obj"
    path.write_text(text)
    if mtl is not None:
        (folder / "material.mtl").write_text(mtl)
    return path


@pytest.mark.parametrize("mtl, missing", [
    (None, "material.mtl"),
    ("newmtl m\nKd 1 1 1\nmap_Kd texture_map.png\n", "texture_map.png"),
])
def test_a_missing_texture_is_called_missing_not_constant(tmp_path, mtl, missing):
    path = _obj_with_material(tmp_path, mtl)
    a = annotate_file(path, Options(n_reference=4000, n_probes=400))
    assert a.appearance is None
    assert a.colour_note.startswith(f"texture file is MISSING: {missing}")
    assert "constant" not in a.colour_note
    assert "appearance: not checked (texture file is MISSING" in rp.summary(a, Options())
    with pytest.raises(U6DError, match=f"--texture on, but the texture file is MISSING: {missing}"):
        annotate_file(path, Options(texture="on", n_reference=4000, n_probes=400))


def test_a_present_material_without_an_image_is_not_called_missing(tmp_path):
    path = _obj_with_material(tmp_path, "newmtl m\nKd 0.5 0.5 0.5\n")
    a = annotate_file(path, Options(n_reference=4000, n_probes=400))
    assert "MISSING" not in a.colour_note
