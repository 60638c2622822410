"""Procedural training shapes: determinism, valid meshes, honest symmetries, no novel copies."""

from __future__ import annotations

import json

import numpy as np
import pytest

from u6d_bench.datasets.synth import shapes
from u6d_bench.datasets.synth.objects import CATALOGUE, get_object, object_ids
from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import rotation_about_axis

N = 24  # shapes checked (each costs ~0.3 s to build)


@pytest.fixture(scope="module")
def drawn():
    return [shapes.procedural_object(i) for i in shapes.procedural_ids(N)]


def test_ids_never_collide_with_the_benchmark_objects():
    ids = object_ids("procedural:5")
    assert ids == [1001, 1002, 1003, 1004, 1005]
    assert not set(ids) & set(CATALOGUE)
    assert get_object(1003) is shapes.procedural_object(1003)
    for bad in ("procedural:x", "procedural:0", "procedural:", "proc:3"):
        with pytest.raises(U6DError):
            object_ids(bad)
    with pytest.raises(U6DError):
        get_object(1000)  # neither a catalogue nor a procedural id


def test_same_id_same_mesh_in_a_fresh_build():
    a = shapes.procedural_object(1007)
    shapes.procedural_object.cache_clear()
    b = shapes.procedural_object(1007)
    assert a is not b
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert np.array_equal(a.mesh.faces, b.mesh.faces)
    assert np.array_equal(a.color, b.color) and a.source == b.source


def test_meshes_are_valid_varied_and_watertight_where_built_so(drawn):
    families = set()
    for o in drawn:
        m = o.mesh
        assert 1001 <= o.obj_id and o.split == "train"
        assert np.isfinite(m.vertices).all() and m.area > 0
        assert len(m.faces) and m.faces.max() < len(m.vertices)
        assert np.all(m.area_faces > 0) or m.area_faces.min() >= 0
        ext = m.extents
        assert 0.01 < ext.max() < 0.25, (o.obj_id, ext)  # tabletop-object sized
        assert np.allclose(m.bounds.mean(axis=0), 0.0, atol=1e-9)  # BOP: box centre
        family = o.name.removeprefix("proc_").split("_")[0]
        families.add(family)
        if family != "union":  # unions drop inner faces and are open along the seams
            assert m.is_watertight, (o.obj_id, o.name)
        assert np.all((o.color >= 0) & (o.color <= 1))
    assert families == set(shapes.FAMILIES)
    assert any("bent" in o.name for o in drawn) and any("dented" in o.name for o in drawn)


def test_declared_symmetries_map_each_shape_onto_itself(drawn):
    """Training labels (orbit positives) and textures rely on the specs being true."""
    from scipy.spatial import cKDTree
    from trimesh.sample import sample_surface

    rng = np.random.default_rng(0)
    checked = 0
    for o in drawn:
        if o.spec.case == 1:
            continue
        p, _ = sample_surface(o.mesh, 3000, seed=1)
        tree = cKDTree(sample_surface(o.mesh, 40000, seed=2)[0])
        if o.spec.axis is not None:
            Rs = [rotation_about_axis(np.asarray(o.spec.axis), a) for a in rng.uniform(0, 6, 3)]
            ts = [np.zeros(3)] * 3
        else:
            Rs, ts = o.spec.R, o.spec.t
        for R, t in zip(Rs, ts):
            d = tree.query(p @ np.asarray(R).T + t)[0]
            assert np.percentile(d, 99) < 0.003, (o.obj_id, o.name)
        checked += 1
    assert checked >= 3


def test_no_shape_is_a_scaled_copy_of_a_novel_object(drawn):
    # independent of the generator's own gate: every novel object, every rotation
    novel = [(i, shapes._normalised_points(get_object(i).mesh)) for i in object_ids("novel")]
    for o in drawn:
        p = shapes._normalised_points(o.mesh)
        for i, q in novel:
            assert shapes.shape_distance(p, q) >= shapes.MIN_NOVEL_DISTANCE, (o.obj_id, i)


def test_the_distance_catches_scaled_rotated_copies_of_every_novel_object():
    rng = np.random.default_rng(3)
    for i in object_ids("novel"):
        m = get_object(i).mesh.copy()
        ax = rng.normal(size=3)
        T = np.eye(4)
        T[:3, :3] = rotation_about_axis(ax / np.linalg.norm(ax), rng.uniform(0, np.pi))
        m.apply_transform(T)
        m.apply_scale(rng.uniform(0.6, 1.8))
        oid, dist = shapes.nearest_novel(m)
        assert oid == i and dist < shapes.MIN_NOVEL_DISTANCE, (i, oid, dist)


def test_a_procedural_training_tree(tmp_path):
    from u6d_bench.datasets.synth.generate import MANIFEST, make_synthetic

    out = make_synthetic(tmp_path / "t", preset="clutter-tiny", seed=2,
                         object_set="procedural:10", scenes=1, frames=1, layout="packed")
    man = json.loads((out / MANIFEST).read_text())
    assert man["split"] == "train" and man["object_set"] == "procedural:10"
    assert [o["obj_id"] for o in man["objects"]] == list(range(1001, 1011))
    assert (out / "train" / "000000" / "scene_gt.json").is_file()
    assert not (out / "test_targets_bop19.json").exists()
    gt = json.loads((out / "train" / "000000" / "scene_gt.json").read_text())
    assert {g["obj_id"] for g in gt["0"]} <= set(range(1001, 1011)) and len(gt["0"]) >= 8
    assert len(list((out / "models").glob("obj_*.ply"))) == 10
