"""Batch mode: what counts as an object, what is skipped, and input labels that disagree.

Real meshes: the decimated LM-O and YCB-V models of tests/data (see their attribution).
"""

import json
import shutil
from pathlib import Path

from click.testing import CliRunner

from u6d_bench.cli.annotate import main
from u6d_bench.symmetry import SymmetrySpec
from u6d_bench.symmetry.annotate.batch import discover, label_disagreement

DATA = Path(__file__).parents[2] / "data"
YCB = DATA / "datasets" / "meshes"
LMO = DATA / "datasets" / "lmo" / "models"
SYM = DATA / "symmetry"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _mixed_tree(root: Path) -> Path:
    """Top-level meshes, a subfolder of several objects, a YCB-style object folder."""
    root.mkdir()
    shutil.copy(YCB / "ycbv_003_cracker_box.obj", root / "cracker.obj")
    (root / "notes.txt").write_text("not a mesh\n")
    parts = root / "lmo_parts"
    parts.mkdir()
    for i in (1, 5, 6, 8):
        shutil.copy(LMO / f"obj_{i:06d}.ply", parts / f"part{i}.ply")
    can = root / "005_tomato_soup_can"
    can.mkdir()
    shutil.copy(YCB / "ycbv_005_tomato_soup_can.obj", can / "textured.obj")
    shutil.copy(YCB / "ycbv_005_tomato_soup_can.obj", can / "textured_simple.obj")
    (can / "texture_map.png").write_bytes(b"\x89PNG")
    return root


def test_one_object_per_mesh_recursively(tmp_path):
    found = discover(_mixed_tree(tmp_path / "mixed"))
    assert found.layout == "meshes"
    names = [(it.obj_id, it.name, it.path.name) for it in found.items]
    assert names == [
        (1, "005_tomato_soup_can", "textured.obj"),
        (2, "cracker", "cracker.obj"),
        (3, "part1", "part1.ply"),
        (4, "part5", "part5.ply"),
        (5, "part6", "part6.ply"),
        (6, "part8", "part8.ply"),
    ]
    ((path, why),) = found.skipped
    assert path.name == "textured_simple.obj" and "another version" in why
    assert found.other_files == 2  # notes.txt, texture_map.png


def test_bop_models_folder_and_dataset_root(tmp_path):
    models = tmp_path / "lmo" / "models"
    models.mkdir(parents=True)
    for i in (1, 5):
        shutil.copy(LMO / f"obj_{i:06d}.ply", models / f"obj_{i:06d}.ply")
    shutil.copy(YCB / "ycbv_003_cracker_box.obj", models / "extra.obj")
    (models / "models_eval").mkdir()
    (models / "models_info.json").write_text("{}")
    for folder in (models, tmp_path / "lmo"):
        found = discover(folder)
        assert found.layout == "bop" and found.models_dir == models
        assert [it.obj_id for it in found.items] == [1, 5]
        reasons = {p.name: why for p, why in found.skipped}
        assert "not named obj_NNNNNN" in reasons["extra.obj"]
        assert "subfolder of a BOP models folder" in reasons["models_eval"]


def test_label_disagreement():
    cont = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    assert label_disagreement(cont, SymmetrySpec.continuous((0, 0, 1), (0, 0, 0))) is None
    msg = label_disagreement(cont, SymmetrySpec.none())
    assert "C-inf (symmetries_continuous)" in msg and "found C1" in msg
    tilted = SymmetrySpec.continuous((1, 0, 0), (0, 0, 0))
    assert "90 deg" in label_disagreement(cont, tilted)
    assert "C1 (no symmetry fields)" in label_disagreement({"diameter": 1}, tilted)
    assert label_disagreement(None, tilted) is None


def test_batch_cli_says_what_it_skipped_and_warns_on_labels(tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    shutil.copy(SYM / "lmo_obj_000001_ape_decimated.ply", models / "obj_000001.ply")
    shutil.copy(YCB / "ycbv_003_cracker_box.obj", models / "extra.obj")
    # A wrong label: the ape has no continuous axis.
    wrong = {"diameter": 102.1, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    (models / "models_info.json").write_text(json.dumps({"1": wrong}))
    out = tmp_path / "specs"
    r = run(models, "-o", out, "--json", "--time-budget", "60")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)  # stdout stays machine-readable
    assert [row["obj_id"] for row in rows] == [1]
    assert "skipped" in r.stderr and "extra.obj" in r.stderr
    assert "object 1" in r.stderr and "C-inf (symmetries_continuous)" in r.stderr
    assert "found C1" in rows[0]["input_label_differs"]
    info = json.loads((out / "models_info.json").read_text())
    assert "symmetries_continuous" not in info["1"] and info["1"]["diameter"] == 102.1
