"""The cluttered presets: MuJoCo-settled piles, symmetric textures, the fallback layout."""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from u6d_bench.datasets.synth import make_synthetic
from u6d_bench.datasets.synth.objects import get_object, object_ids
from u6d_bench.datasets.synth.presets import get_preset
from u6d_bench.datasets.synth.textures import albedo_at, canonical_points, texture_for
from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis

mujoco = pytest.importorskip("mujoco", reason="the physics extra (MuJoCo) is not installed")


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def clutter_tree(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("clutter") / "tree"
    return make_synthetic(out, preset="clutter-tiny", seed=3, scenes=1, frames=2)


def _hull_distance(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """Smallest distance between two convex hulls (negative: they overlap)."""
    pa = np.concatenate([a.vertices, a.sample(400, seed=0)])
    d = trimesh.proximity.signed_distance(b, pa)  # > 0 inside b
    return float(-d.max())


def test_piles_rest_on_the_table_touching_and_stacked():
    from u6d_bench.datasets.synth.physics import settle_pile

    ids = object_ids("novel")
    placements, region = settle_pile(ids, np.random.default_rng(5))
    hulls = []
    lifted = 0
    for p in placements:
        hull = get_object(p.obj_id).mesh.convex_hull.copy()
        hull.apply_transform(np.vstack([np.column_stack([p.R, p.t]), [0, 0, 0, 1]]))
        z0 = hull.vertices[:, 2].min()
        assert z0 > -2e-3, f"object {p.obj_id} sinks {z0 * 1000:.1f} mm into the table"
        lifted += z0 > 5e-3  # resting on another object, not on the table
        hulls.append(hull)
    assert 0.05 < region < 0.6
    touching = 0
    for i in range(len(hulls)):
        for j in range(i + 1, len(hulls)):
            d = _hull_distance(hulls[i], hulls[j])
            assert d > -4e-3, f"objects {ids[i]} and {ids[j]} interpenetrate by {-d * 1e3:.1f} mm"
            touching += d < 3e-3
    # A pile, not a spread-out layout: many pairs in contact.
    assert touching >= len(ids) // 2
    assert lifted >= 1
    # Same seed, same pile.
    again, _ = settle_pile(ids, np.random.default_rng(5))
    assert all(np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)
               for a, b in zip(placements, again))


@pytest.mark.parametrize("obj_id", object_ids("all"))
def test_textures_have_exactly_the_declared_symmetries(obj_id):
    obj = get_object(obj_id)
    tex = texture_for(obj_id, obj.color, obj.spec)
    p = obj.mesh.sample(500, seed=1) if hasattr(obj.mesh, "sample") else obj.mesh.vertices
    base = albedo_at(tex, obj.spec, p, seed=obj_id)
    spec = obj.spec
    images = []
    if spec.axis is not None:
        for a in (0.7, 2.1, 4.0):
            R = rotation_about_axis(spec.axis, a)
            images.append((p - spec.axis_point) @ R.T + spec.axis_point)
    if spec.case in (2, 3):
        images += [p @ R.T + t for R, t in zip(spec.R[1:], spec.t[1:])]
    if spec.case == 4:
        R = random_rotations(3, np.random.default_rng(0))
        images += [(p - spec.sphere_center) @ r.T + spec.sphere_center for r in R]
    for q in images:
        assert np.allclose(canonical_points(spec, q), canonical_points(spec, p), atol=1e-9)
        assert np.allclose(albedo_at(tex, spec, q, seed=obj_id), base, atol=1e-9)


def test_textured_objects_are_not_uniform():
    kinds = {}
    for oid in object_ids("all"):
        obj = get_object(oid)
        tex = texture_for(oid, obj.color, obj.spec)
        kinds[oid] = tex.kind
        alb = albedo_at(tex, obj.spec, obj.mesh.sample(2000, seed=2), seed=oid)
        spread = float(np.ptp(alb, axis=0).max())
        if tex.kind == "uniform":
            assert spread == 0.0
        else:
            assert spread > 0.2, f"object {oid} ({tex.kind}) looks uniform"
    assert "uniform" in kinds.values() and len(set(kinds.values())) >= 4


def test_clutter_tree_is_heavily_occluded_and_reproducible(clutter_tree, tmp_path):
    man = json.loads((clutter_tree / "u6d_synth.json").read_text())
    assert man["layout"].startswith("pile (mujoco ")
    assert {o["texture"] for o in man["objects"]} >= {"uniform", "stripes"}
    assert all(len(s["obj_ids"]) >= 8 for s in man["scene_objects"])
    vis = [e["visib_fract"] for f in sorted(clutter_tree.glob("test/*/scene_gt_info.json"))
           for ims in json.loads(f.read_text()).values() for e in ims]
    vis = np.array(vis)
    # Piles occlude: some instance under half visible even in one scene (the preset's share,
    # ~30 %, needs more frames to measure: tests/baselines/test_demo.py checks it).
    assert (vis < 0.5).any() and (vis >= 0.9).any()
    again = make_synthetic(tmp_path / "again", preset="clutter-tiny", seed=3, scenes=1, frames=2)
    mine, theirs = _digest(clutter_tree), _digest(again)
    mine.pop("u6d_synth.json"), theirs.pop("u6d_synth.json")  # holds no path, but be safe
    assert mine == theirs


def test_without_mujoco_the_packed_layout_is_used_and_said(monkeypatch, tmp_path):
    from u6d_bench.datasets.synth import physics

    monkeypatch.setattr(physics, "engine_version", lambda: None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tree = make_synthetic(tmp_path / "t", preset="clutter-tiny", seed=0, scenes=1, frames=1)
    assert any("MuJoCo" in str(w.message) and "packed" in str(w.message) for w in caught)
    man = json.loads((tree / "u6d_synth.json").read_text())
    assert man["layout"] == "packed"
    assert get_preset("clutter-tiny").layout == "pile"


def test_pile_layout_without_mujoco_is_a_clear_error(monkeypatch):
    import builtins

    from u6d_bench.datasets.synth import physics
    from u6d_bench.errors import U6DError

    real_import = builtins.__import__

    def no_mujoco(name, *a, **k):
        if name == "mujoco":
            raise ImportError("no mujoco")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_mujoco)
    with pytest.raises(U6DError, match=r"u6d-bench\[physics\]"):
        physics.settle_pile([13, 14], np.random.default_rng(0))


def test_visibility_histogram_bins_and_info_line(clutter_tree, tmp_path):
    from click.testing import CliRunner

    from u6d_bench.cli.bench import main
    from u6d_bench.datasets.visibility import visibility_histogram

    h = visibility_histogram(np.array([0.05, 0.1, 0.29, 0.3, 0.95, 1.0, np.nan]))
    assert h["bins"][0] == "0-0.1" and h["bins"][-1] == "0.9-1"
    assert h["counts"] == [1, 2, 1, 0, 0, 2] and h["unknown"] == 1
    assert h["share_below_0.5"] == round(4 / 6, 4)
    out = tmp_path / "c.u6d"
    r = CliRunner().invoke(main, ["build", "synthetic", str(clutter_tree), "-o", str(out)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["info", str(out)])
    assert r.exit_code == 0 and "visible  0-0.1:" in r.output and "under half visible" in r.output
