"""BOP loader: a miniature tree with every optional file, and the real LM-O tree."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.datasets._dataset_trees import EGGBOX, GLUE, copy_lmo, make_bop
from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.bop import BopDataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.synthetic import SyntheticDataset
from u6d_bench.datasets.visibility import require_visibility, visibility_record
from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.symmetry.spec import SymmetrySpec

#: The miniature tree of these tests (tests/conftest.py: dataset_tree, dataset_copy).
DATASET_TREE = "bop"


def test_frames_gt_and_optional_files(dataset_tree, monkeypatch):
    import PIL.Image

    monkeypatch.setattr(PIL.Image, "open", lambda *a, **k: pytest.fail("image read"))
    root, truth = dataset_tree
    ds = BopDataset(root, targets=False)
    assert ds.split == "test" and ds.name == "toyds-test" and ds.spec_dataset == "toyds"
    frames = list(ds.frames())
    assert [(f.scene_id, f.im_id) for f in frames] == [(s, i) for s in (1, 2) for i in range(3)]
    f = frames[4]  # scene 2, image 1
    assert f.K[0, 0] == pytest.approx(574.41)  # scene_camera.json wins over camera.json
    assert (f.width, f.height, f.depth_scale_mm) == (640, 480, 0.1)
    assert f.rgb_path.as_posix().endswith("test/000002/rgb/000001.png")
    for fr in frames:
        got = ds.gt(fr)
        want = truth[(fr.scene_id, fr.im_id)]
        assert [g.obj_id for g in got] == [w[0] for w in want]
        for g, (_, R, t, vf) in zip(got, want):
            assert np.allclose(g.R, R, atol=1e-9) and np.allclose(g.t_m, t)  # mm -> m
            assert g.visib_fract == pytest.approx(vf)
    objs = ds.objects()
    assert sorted(objs) == [1, 2, 3] and objs[1].units == "mm"


def test_models_info_symmetries(dataset_tree):
    root, _ = dataset_tree
    specs = BopDataset(root).dataset_specs()
    assert specs[1].group_name == "D-inf" and specs[2].group_name == "D2"
    assert specs[3].case == 1


def test_targets_restrict_images_and_objects(dataset_tree):
    root, _ = dataset_tree
    ds = BopDataset(root)  # test_targets_bop19.json present: used by default
    assert [(f.scene_id, f.im_id) for f in ds.frames()] == [(1, 0), (1, 2), (2, 0), (2, 2)]
    f0 = next(ds.frames())
    assert [g.obj_id for g in ds.gt(f0)] == [3]
    assert ds.provenance()["targets"] == "test_targets_bop19.json"


def test_build_uses_models_info_specs(dataset_tree, tmp_path):
    root, _ = dataset_tree
    b = build_bundle(BopDataset(root, targets=False), tmp_path / "t.u6d", n_points=300)
    assert b.split == "toyds-test" and b.manifest["model_frame"] == "bop"
    assert b.manifest["spec_sources"] == {
        "1": "models_info.json",
        "2": "models_info.json",
        "3": "models_info.json",
    }
    assert b.objects[1].spec.group_name == "D-inf"
    # cylinder r=30 h=100 mm: diameter = box diagonal of its 60x60x100 box... in metres
    assert b.objects[1].box_diagonal_m == pytest.approx(np.linalg.norm([0.06, 0.06, 0.1]), rel=1e-6)
    assert b.objects[1].diameter_m == pytest.approx(np.hypot(0.06, 0.1), rel=1e-6)
    assert np.abs(b.objects[2].points).max(axis=0) == pytest.approx([0.02, 0.03, 0.04], abs=1e-9)


def test_specs_dir_overrides(dataset_tree, tmp_path):
    root, _ = dataset_tree
    d = tmp_path / "specs"
    d.mkdir()
    SymmetrySpec.none().to_yaml(d / "000001_can.yaml")
    b = build_bundle(BopDataset(root, targets=False), tmp_path / "t.u6d", n_points=50, specs=d)
    assert b.objects[1].spec.case == 1 and b.manifest["spec_sources"]["1"] == str(d)
    assert b.objects[2].spec.group_name == "D2"


def test_specs_from_symmetry_specs_folder(dataset_tree, tmp_path, monkeypatch):
    root, _ = dataset_tree
    monkeypatch.setenv("U6D_DATA", str(tmp_path / "data"))
    d = tmp_path / "data" / "symmetry_specs" / "toyds"
    d.mkdir(parents=True)
    SymmetrySpec.finite([np.diag([-1.0, -1, 1, 1])]).to_yaml(d / "3_ape.yaml")
    b = build_bundle(BopDataset(root, targets=False), tmp_path / "t.u6d", n_points=50)
    assert b.objects[3].spec.group_name == "C2"
    assert b.manifest["spec_sources"]["3"] == "symmetry_specs/toyds"


def test_corrupt_json_names_line(dataset_copy):
    root, _ = dataset_copy
    p = root / "test/000002/scene_gt.json"
    p.write_text('{"0": [\n{"obj_id": 1,\n "cam_R_m2c": [1, 0\n')
    ds = BopDataset(root, targets=False)
    with pytest.raises(U6DError, match=r"scene_gt\.json:\d+: scene_gt\.json is not valid JSON"):
        list(ds.frames())


def test_missing_files(dataset_copy):
    root, _ = dataset_copy
    (root / "test/000001/scene_gt.json").unlink()
    with pytest.raises(U6DError, match=r"000001/scene_gt\.json: scene_gt\.json not found"):
        list(BopDataset(root, targets=False).frames())
    shutil.rmtree(root / "test/000001")
    (root / "test/000002/scene_camera.json").unlink()
    (root / "camera.json").unlink()
    with pytest.raises(U6DError, match="no camera intrinsics"):
        list(BopDataset(root, targets=False).frames())


def test_camera_json_fallback(dataset_copy):
    root, _ = dataset_copy
    (root / "test/000001/scene_camera.json").unlink()
    f = next(BopDataset(root, targets=False).frames())
    assert f.K[0, 0] == pytest.approx(572.41) and f.depth_scale_mm == 1.0


def test_unknown_split_and_object(dataset_copy):
    root, _ = dataset_copy
    with pytest.raises(U6DError, match=r"unknown split 'val'.*use one of: test"):
        BopDataset(root, split="val")
    (root / "models/obj_000002.ply").unlink()
    with pytest.raises(U6DError, match="object 2.*obj_000002.ply is missing"):
        BopDataset(root).objects()
    info = json.loads((root / "models/models_info.json").read_text())
    del info["2"]
    (root / "models/models_info.json").write_text(json.dumps(info))
    ds = BopDataset(root, targets=False)
    with pytest.raises(
        U6DError, match=r"scene_gt\.json \(object 2\): GT lists object 2, which has no"
    ):
        ds.gt(next(ds.frames()))
    # restricting to the objects that have models works
    ds = BopDataset(root, targets=False, obj_ids=[1, 3])
    assert {g.obj_id for f in ds.frames() for g in ds.gt(f)} == {1, 3}


def test_model_in_metres_detected(dataset_copy, tmp_path):
    import trimesh

    root, _ = dataset_copy
    p = root / "models/obj_000002.ply"
    m = trimesh.load(p, process=False)
    m.apply_scale(0.001)
    p.write_bytes(trimesh.exchange.ply.export_ply(m))
    with pytest.raises(U6DError, match=r"object 2.*diameter is .* looks like m read as mm"):
        build_bundle(BopDataset(root, targets=False), tmp_path / "x.u6d", n_points=50)


def test_synthetic_kind_finds_its_split(tmp_path):
    root = tmp_path / "synth"
    make_bop(root, scenes=(0,), n_images=2)
    (root / "test").rename(root / "train_pbr")
    ds = open_dataset("synthetic", root)
    assert isinstance(ds, SyntheticDataset)
    assert ds.split == "train_pbr" and ds.name == "synthetic-train_pbr"
    (root / "train_pbr").rename(root / "test")
    assert open_dataset("synthetic", root).name == "synthetic"


# ---------------------------------------------------------------------- real LM-O
@pytest.fixture(scope="module")
def lmo(tmp_path_factory):
    return copy_lmo(tmp_path_factory.mktemp("real"))


def test_real_lmo_tree(lmo):
    ds = open_dataset("bop", lmo)
    assert ds.dataset == "lmo" and ds.split == "test"
    frames = list(ds.frames())
    assert len(frames) == 200 and frames[0].im_id == 3
    assert frames[0].K[0, 0] == pytest.approx(572.4114)  # from the scene's camera.json
    assert (frames[0].width, frames[0].height) == (640, 480)
    gt = [g for f in frames for g in ds.gt(f)]
    assert len(gt) == 1517
    assert sorted({g.obj_id for g in gt}) == [1, 5, 6, 8, 9, 10, 11, 12]
    first = ds.gt(frames[0])[0]
    assert first.obj_id == 1 and first.t_m == pytest.approx([0.16168946, -0.11374033, 1.11283113])
    # LM-O's own rotations are up to ~0.01 off orthonormal: repaired and counted
    assert ds.rotation_stats()["gt_rotations_repaired"] > 0
    assert all(np.abs(g.R.T @ g.R - np.eye(3)).max() < 1e-9 for g in gt)
    assert ds.objects()[10].name == "eggbox"


def test_real_lmo_needs_specs(lmo, tmp_path, monkeypatch):
    monkeypatch.setenv("U6D_DATA", str(tmp_path / "nodata"))
    import u6d_bench.datasets.build as build

    monkeypatch.setattr(build, "spec_search_dirs", lambda name: [tmp_path / "none" / name])
    with pytest.raises(
        U6DError, match=r"no symmetry spec for objects \[1, 5, 6, 8, 9, 10, 11, 12\]"
    ) as e:
        build_bundle(open_dataset("bop", lmo), tmp_path / "l.u6d")
    assert not (tmp_path / "l.u6d").exists()
    # The missing file is named first, and the fix starts with it.
    assert e.value.message.startswith(f"{lmo / 'models' / 'models_info.json'} not found")
    assert e.value.hint.startswith("copy the dataset's models_info.json into")


def test_real_lmo_bundle_with_facts_specs(lmo, tmp_path, monkeypatch):
    import u6d_bench.datasets.build as build

    monkeypatch.setattr(build, "spec_search_dirs", lambda name: [tmp_path / "none" / name])
    specs = tmp_path / "specs"
    specs.mkdir()
    for oid, name, T in ((10, "eggbox", EGGBOX), (11, "glue", GLUE)):
        spec = SymmetrySpec.from_bop({"symmetries_discrete": [T]}, obj=oid)
        spec.to_yaml(specs / f"{oid:06d}_{name}.yaml")
    for oid, name in (
        (1, "ape"),
        (5, "can"),
        (6, "cat"),
        (8, "driller"),
        (9, "duck"),
        (12, "holepuncher"),
    ):
        SymmetrySpec.none().to_yaml(specs / f"{oid}_{name}.yaml")
    # The real tree has no scene_gt_info.json: said at build time, recorded in the bundle.
    with pytest.warns(U6DWarning, match=r"visibility unknown for 1517 of 1517 GT instances"):
        b = build_bundle(open_dataset("bop", lmo), tmp_path / "l.u6d", specs=specs)
    assert b.manifest["visibility"]["status"] == "unknown"
    with pytest.raises(U6DError, match="--bop19 needs each GT instance's visible fraction"):
        require_visibility(b)
    assert b.split == "lmo-test" and len(b.gt) == 1517 and len(b.images) == 200
    assert b.objects[10].spec.group_name == "C2" and b.objects[11].spec.group_name == "C2"
    assert b.objects[1].spec.case == 1
    # eggbox's 180 degree turn has a translation of (0.23, 0.69, -0.08) mm: kept in metres
    assert b.objects[10].spec.t[1] == pytest.approx(
        [0.000232611, 0.000694388, -0.0000792063], abs=1e-9
    )
    assert b.manifest["gt_rotations_repaired"] == 1517
    assert (tmp_path / "l.u6d").stat().st_size < 2_000_000


def test_u6d_synth_tree_builds(tmp_path):
    """The tree `u6d-bench synth` writes is read by the synthetic kind with its own specs."""
    from u6d_bench.datasets.synth import make_synthetic

    root = make_synthetic(tmp_path / "syn", preset="tiny", seed=3, scenes=1, frames=1)
    ds = open_dataset("synthetic", root)
    assert ds.camera == "realsense" and ds.name == "synthetic"
    b = build_bundle(ds, tmp_path / "s.u6d", n_points=200)
    assert b.split == "synthetic" and b.camera == "realsense"
    assert set(b.manifest["spec_sources"].values()) == {"models_info.json"}
    assert b.manifest["synth"]["seed"] == 3 and b.manifest["targets"] == "test_targets_bop19.json"
    info = json.loads((root / "models" / "models_info.json").read_text())
    for oid, o in b.objects.items():
        assert o.name == info[str(oid)]["name"]
        assert o.spec.is_close(SymmetrySpec.from_bop(info[str(oid)]))
        assert o.diameter_m == pytest.approx(info[str(oid)]["diameter"] / 1000, rel=1e-4)
    with pytest.raises(U6DError, match="rendered with the realsense camera, not kinect"):
        open_dataset("synthetic", root, camera="kinect")


def test_spec_in_wrong_frame_is_reported(dataset_copy, tmp_path):
    """A spec that does not map the model onto itself (a shifted model) gets a warning."""
    import trimesh

    from u6d_bench.errors import U6DWarning

    root, _ = dataset_copy
    p = root / "models/obj_000002.ply"
    m = trimesh.load(p, process=False)
    m.apply_translation([25.0, 0.0, 0.0])  # the box's D2 axes no longer pass through it
    p.write_bytes(trimesh.exchange.ply.export_ply(m))
    with pytest.warns(U6DWarning, match=r"object 2 \(obj_000002\): its symmetry spec \(D2\)"):
        b = build_bundle(BopDataset(root, targets=False), tmp_path / "w.u6d", n_points=500)
    assert b.objects[2].spec.group_name == "D2"  # reported, not changed


def test_bop_ycbv_keeps_its_own_spec_folder(tmp_path):
    make_bop(tmp_path / "ycbv", scenes=(48,), n_images=1)
    ds = BopDataset(tmp_path / "ycbv")
    assert ds.spec_dataset == "ycbv-bop" and ds.objects()[1].name == "002_master_chef_can"
    assert "centre" in ds.provenance()["model_frame"]


def test_spec_search_order(monkeypatch, tmp_path):
    """$U6D_DATA/symmetry_specs/<dataset>, the checkout's reviewed files, the installed copy."""
    import sys

    import u6d_bench.datasets.build as build

    monkeypatch.undo()  # drop the hermetic fixture's replacement
    monkeypatch.setenv("U6D_DATA", str(tmp_path))
    checkout = Path(__file__).resolve().parents[2] / "symmetry_specs" / "lmo"
    installed = Path(sys.prefix) / "share" / "u6d-bench" / "symmetry_specs" / "lmo"
    assert build.spec_search_dirs("lmo") == [
        tmp_path / "symmetry_specs" / "lmo",
        checkout,
        installed,
    ]


@pytest.mark.parametrize(
    "file, content, message",
    [
        ("test/000001/scene_gt.json", {"x": []}, "keys must be image ids"),
        ("test/000001/scene_gt.json", [1, 2], "must be a JSON object keyed by image id"),
        ("test/000001/scene_gt.json", {"0": [5]}, "image 0, instance 0: needs obj_id"),
        (
            "test/000001/scene_gt.json",
            {"0": [{"obj_id": 1, "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": "x"}]},
            "image 0, instance 0: needs obj_id",
        ),
        ("test/000001/scene_camera.json", {"0": {"cam_K": [1, 2]}}, "image 0: cam_K must be 9"),
        ("camera.json", {"fx": 1, "width": "wide", "height": 4}, "width and height must be"),
        (
            "models/models_info.json",
            {"1": {"symmetries_discrete": [[1, 2]]}, "2": {}, "3": {}},
            "16 finite",
        ),
        ("test_targets_bop19.json", [{"im_id": 0}], "entry 0 needs scene_id"),
    ],
)
def test_malformed_bop_files(dataset_copy, tmp_path, file, content, message):
    root, _ = dataset_copy
    (root / file).write_text(json.dumps(content))
    with pytest.raises(U6DError, match=message):
        ds = BopDataset(root)
        build_bundle(ds, tmp_path / "x.u6d", n_points=20)
    assert not (tmp_path / "x.u6d").exists()


def test_visibility_recorded_and_required(tmp_path, recwarn):
    """A tree with scene_gt_info.json builds silently with visibility known; one without
    it in one scene warns, names the file, and the bundle refuses --bop19."""
    root = tmp_path / "full"
    make_bop(root)
    b = build_bundle(open_dataset("bop", root), tmp_path / "full.u6d")
    # (the tree has no test_targets_bop19.json: that warning names the tmp folder)
    assert not [w for w in recwarn if "visibility" in str(w.message).replace(str(tmp_path), "")]
    assert b.manifest["visibility"] == {
        "status": "known",
        "known_for": len(b.gt),
        "gt_instances": len(b.gt),
        "source": "scene_gt_info.json",
    }
    require_visibility(b)  # no error
    (root / "test" / "000002" / "scene_gt_info.json").unlink()
    with pytest.warns(U6DWarning, match=r"1 scene lacks it, e.g. .*000002.scene_gt_info.json"):
        b = build_bundle(open_dataset("bop", root), tmp_path / "part.u6d")
    assert b.manifest["visibility"]["status"] == "partial"
    half = int((b.gt.scene_id == 2).sum())
    with pytest.raises(U6DError, match=rf"none for {half} of {len(b.gt)} GT instances") as e:
        require_visibility(b)
    assert "rebuild the bundle" in e.value.hint


def test_visibility_record_of_old_bundles():
    assert visibility_record(np.array([0.5, np.nan]))["status"] == "partial"
    assert visibility_record(np.array([np.nan]))["status"] == "unknown"
    assert visibility_record(np.zeros(0))["status"] == "known"
