"""The raw BOP tables a bundle keeps for the BOP modes (datasets/bop_tables.py)."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest

from tests.datasets._dataset_trees import make_bop
from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.bop_tables import TARGETS24, read_ply_vertices
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.bundle import FORMAT_VERSION, load_bundle
from u6d_bench.errors import U6DError


def _perturb_rotations(root, scale=3e-3, seed=0):
    """Make the tree's GT rotations off orthonormal, as BOP's rounded ones are."""
    rng = np.random.default_rng(seed)
    for path in sorted((root / "test").glob("*/scene_gt.json")):
        doc = json.loads(path.read_text())
        for entries in doc.values():
            for e in entries:
                e["cam_R_m2c"] = (np.asarray(e["cam_R_m2c"]) + rng.normal(0, scale, 9)).tolist()
        path.write_text(json.dumps(doc))


def test_bundle_keeps_raw_gt_targets_models_info_and_vertices(tmp_path):
    root = tmp_path / "tree"
    make_bop(root, targets=True)
    _perturb_rotations(root)
    (root / TARGETS24).write_text(json.dumps([{"scene_id": 2, "im_id": 1},
                                              {"scene_id": 1, "im_id": 0}]))
    b = build_bundle(open_dataset("bop", root), tmp_path / "b.u6d")
    assert b.manifest["format_version"] == FORMAT_VERSION == 2
    t = b.bop
    assert t is not None and t.dataset == "tree"
    assert t.sources == {"bop19": "test_targets_bop19.json", "bop24": TARGETS24}
    # every GT of the images either list names, all objects, scene_gt.json order
    raw = json.loads((root / "test" / "000001" / "scene_gt.json").read_text())
    sel = (t.gt["scene_id"] == 1) & (t.gt["im_id"] == 0)
    assert t.gt["gt_id"][sel].tolist() == list(range(len(raw["0"])))
    np.testing.assert_array_equal(t.gt["R"][sel], np.array(
        [e["cam_R_m2c"] for e in raw["0"]]).reshape(-1, 3, 3))  # raw: not re-orthonormalised
    np.testing.assert_array_equal(t.gt["t_mm"][sel], [e["cam_t_m2c"] for e in raw["0"]])
    # the default GT table holds the repaired rotations
    assert b.manifest["gt_rotations_repaired"] > 0
    err = np.abs(np.einsum("nji,njk->nik", b.gt.R, b.gt.R) - np.eye(3)).max()
    assert err < 1e-9
    assert np.abs(np.einsum("nji,njk->nik", t.gt["R"], t.gt["R"]) - np.eye(3)).max() > 1e-4
    # targets in file order; BOP24's image order too
    assert t.targets24["scene_id"].tolist() == [2, 1]
    info = json.loads((root / "models" / "models_info.json").read_text())
    assert t.models_info[1]["symmetries_continuous"] == info["1"]["symmetries_continuous"]
    for oid in (1, 2, 3):
        np.testing.assert_array_equal(t.vertices[oid],
                                      read_ply_vertices(root / "models" / f"obj_{oid:06d}.ply"))
    # round trip through the file
    again = load_bundle(tmp_path / "b.u6d").bop
    for k in t.gt:
        np.testing.assert_array_equal(again.gt[k], t.gt[k])


def test_without_target_files_every_gt_and_every_image_is_a_target(tmp_path):
    root = tmp_path / "tree"
    make_bop(root, targets=False)
    t = build_bundle(open_dataset("bop", root), tmp_path / "b.u6d").bop
    keys = set(zip(t.gt["scene_id"].tolist(), t.gt["im_id"].tolist(), t.gt["obj_id"].tolist()))
    t19 = list(zip(t.targets19["scene_id"].tolist(), t.targets19["im_id"].tolist(),
                   t.targets19["obj_id"].tolist()))
    assert set(t19) == keys and t.targets19["inst_count"].sum() == len(t.gt["obj_id"])
    assert len(t.targets24["im_id"]) == len(t.images["im_id"])
    assert "every GT instance" in t.sources["bop19"]


def test_a_format_1_bundle_still_loads_and_the_bop_modes_name_the_rebuild(tmp_path):
    from u6d_bench.evaluation import evaluate
    from u6d_bench.records import ResultTable

    root = tmp_path / "tree"
    make_bop(root)
    cmd = "u6d-bench build bop tree -o b.u6d"
    b = build_bundle(open_dataset("bop", root), tmp_path / "b.u6d", command=cmd)
    # rewrite it as a format-1 bundle: no bop/ members, format_version 1
    old = tmp_path / "old.u6d"
    with zipfile.ZipFile(tmp_path / "b.u6d") as zin, zipfile.ZipFile(old, "w") as zout:
        man = json.loads(zin.read("manifest.json"))
        man.update(json.loads(zin.read("provenance.json")))  # then one manifest held it all
        del man["provenance_member"]
        man["format_version"] = 1
        man["members"] = {k: v for k, v in man["members"].items() if not k.startswith("bop/")}
        zout.writestr("manifest.json", json.dumps(man))
        for name in man["members"]:
            zout.writestr(name, zin.read(name))
    ob = load_bundle(old)
    assert ob.bop is None and len(ob.gt) == len(b.gt)
    res = ResultTable(scene_id=ob.gt.scene_id, im_id=ob.gt.im_id, obj_id=ob.gt.obj_id,
                      score=np.ones(len(ob.gt)), R=ob.gt.R, t_m=ob.gt.t_m,
                      time_s=np.full(len(ob.gt), 0.1), line=np.arange(len(ob.gt)) + 2)
    assert evaluate(ob, res, metrics=["ADD"]).scores["metrics"]["ADD"]["auc_pooled"] > 99
    with pytest.raises(U6DError, match="older u6d-bench") as e:
        evaluate(ob, res, metrics=["ADD"], bop24=True)
    assert cmd in e.value.hint


def test_ply_vertices_ascii_and_binary_keep_every_vertex(tmp_path):
    import trimesh

    mesh = trimesh.creation.box((10.0, 20.0, 30.0))
    v = np.vstack([mesh.vertices, mesh.vertices[:2], [[1e-7, 2.5, 1 / 3]]])  # dup + stray
    m = trimesh.Trimesh(v, mesh.faces, process=False)
    for enc in ("ascii", "binary"):
        p = tmp_path / f"m_{enc}.ply"
        p.write_bytes(m.export(file_type="ply", encoding=enc))
        got = read_ply_vertices(p)
        assert got.shape == (len(v), 3)
        want = v if enc == "ascii" else v.astype(np.float32).astype(np.float64)
        np.testing.assert_allclose(got, want, rtol=1e-7 if enc == "ascii" else 0, atol=0)
    with pytest.raises(U6DError, match="not a PLY"):
        bad = tmp_path / "bad.ply"
        bad.write_bytes(io.BytesIO(b"solid x").getvalue())
        read_ply_vertices(bad)


def test_models_eval_is_what_the_bop_modes_read_when_present(tmp_path):
    import shutil

    import trimesh

    root = tmp_path / "tree"
    make_bop(root)
    ev = root / "models_eval"
    shutil.copytree(root / "models", ev)
    small = trimesh.creation.box((40.0, 60.0, 80.0))  # object 2's eval model: 8 vertices
    small.export(ev / "obj_000002.ply")
    info = json.loads((ev / "models_info.json").read_text())
    info["2"]["diameter"] = 123.456
    (ev / "models_info.json").write_text(json.dumps(info))
    b = build_bundle(open_dataset("bop", root), tmp_path / "b.u6d")
    assert len(b.bop.vertices[2]) == 8 and b.bop.models_info[2]["diameter"] == 123.456
    assert len(b.objects[2].points) > 8  # the default modes keep their own samples
