"""The .u6d bundle: round trip, deterministic bytes, atomic writes, checksums, registry."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from u6d_bench.datasets.bundle import (
    FORMAT_VERSION,
    find_bundle,
    list_bundles,
    load_bundle,
    register_bundle,
    verify_bundle,
    write_bundle,
)
from u6d_bench.errors import U6DError
from u6d_bench.records import GTTable, ImageTable, ObjectModel
from u6d_bench.symmetry.spec import SymmetrySpec

SPECS = {
    1: SymmetrySpec.none(),
    2: SymmetrySpec.finite([np.diag([-1.0, -1.0, 1.0, 1.0])]),
    3: SymmetrySpec.continuous([0, 0, 1], [0.01, 0.0, 0.0], discrete=[np.diag([1.0, -1, -1, 1])]),
    4: SymmetrySpec.sphere([0.0, 0.002, 0.0]),
}


def _tables(seed=0, n_img=4):
    rng = np.random.default_rng(seed)
    objects = {
        i: ObjectModel(
            obj_id=i,
            name=f"obj{i}",
            units="mm",
            spec=s,
            points=rng.normal(size=(50 + i, 3)) * 0.05,
            diameter_m=0.1 + i / 100,
            box_diagonal_m=0.12 + i / 100,
        )
        for i, s in SPECS.items()
    }
    sc = np.repeat([5, 3], n_img // 2)
    im = np.tile(np.arange(n_img // 2), 2)
    images = ImageTable(
        sc,
        im,
        np.tile(np.eye(3), (n_img, 1, 1)) * [600, 600, 1],
        np.full(n_img, 640),
        np.full(n_img, 480),
    )
    G = 7
    pick = rng.integers(0, n_img, G)
    from u6d_bench.geometry.transforms import random_rotations

    gt = GTTable(
        sc[pick],
        im[pick],
        rng.integers(1, 5, G),
        random_rotations(G, rng),
        rng.uniform(0.3, 1, (G, 3)),
        rng.uniform(0, 1, G),
    )
    return objects, gt, images


def _write(path, **kw):
    objects, gt, images = _tables(**kw)
    return write_bundle(
        path,
        objects=objects,
        gt=gt,
        images=images,
        manifest={"split": "toy", "source": "test", "extra": {"a": 1}},
    )


def test_round_trip_records(tmp_path):
    objects, gt, images = _tables()
    write_bundle(
        tmp_path / "a.u6d",
        objects=objects,
        gt=gt,
        images=images,
        manifest={"split": "toy", "source": "test"},
    )
    b = load_bundle(tmp_path / "a.u6d")
    assert b.split == "toy" and b.source == "test"
    assert b.manifest["format_version"] == FORMAT_VERSION
    assert set(b.objects) == set(objects)
    for i, o in objects.items():
        lo = b.objects[i]
        assert np.array_equal(lo.points, o.points)  # exact, float64
        assert lo.diameter_m == o.diameter_m and lo.box_diagonal_m == o.box_diagonal_m
        assert lo.name == o.name and lo.units == "mm"
        assert lo.spec.case == o.spec.case and lo.spec.group_name == o.spec.group_name
        assert np.array_equal(lo.spec.R, o.spec.R) and np.array_equal(lo.spec.t, o.spec.t)
        for f in ("axis", "axis_point", "sphere_center"):
            a, c = getattr(lo.spec, f), getattr(o.spec, f)
            assert (a is None and c is None) or np.array_equal(a, c)
    # GT is sorted by (scene, image, object); every original row is there exactly once
    order = np.lexsort((gt.obj_id, gt.im_id, gt.scene_id))
    assert np.array_equal(b.gt.scene_id, gt.scene_id[order])
    assert np.array_equal(b.gt.R, gt.R[order]) and np.array_equal(b.gt.t_m, gt.t_m[order])
    assert np.array_equal(b.gt.visib_fract, gt.visib_fract[order])
    assert list(zip(b.images.scene_id, b.images.im_id)) == [(3, 0), (3, 1), (5, 0), (5, 1)]
    assert b.image_K(5, 1)[0, 0] == 600
    assert b.manifest["counts"] == {"objects": 4, "images": 4, "scenes": 2, "gt_instances": 7}
    assert b.summary()["gt_instances"] == 7


def test_identical_bytes(tmp_path):
    a = _write(tmp_path / "a.u6d").read_bytes()
    b = _write(tmp_path / "b.u6d").read_bytes()
    assert a == b
    c = _write(tmp_path / "c.u6d", seed=1).read_bytes()
    assert c != a
    with zipfile.ZipFile(tmp_path / "a.u6d") as zf:
        assert zf.namelist()[0] == "manifest.json"
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_manifest_lists_every_member(tmp_path):
    _write(tmp_path / "a.u6d")
    with zipfile.ZipFile(tmp_path / "a.u6d") as zf:
        man = json.loads(zf.read("manifest.json"))
        # provenance.json is outside the checksums (and the id): test_bundle_identity.py
        assert set(man["members"]) == set(zf.namelist()) - {"manifest.json", "provenance.json"}
    assert verify_bundle(tmp_path / "a.u6d")["extra"] == {"a": 1}


def _rewrite(src, dst, change):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = change(info.filename, zin.read(info.filename))
            if data is not None:
                zout.writestr(info, data)


def test_tampered_member_names_member(tmp_path):
    src = _write(tmp_path / "a.u6d")

    def flip(name, data):
        if name == "gt/t_m.npy":
            data = data[:-1] + bytes([data[-1] ^ 1])
        return data

    _rewrite(src, tmp_path / "bad.u6d", flip)
    with pytest.raises(U6DError, match=r"gt/t_m\.npy.*does not match.*Fix: .*rebuild"):
        load_bundle(tmp_path / "bad.u6d")
    with pytest.raises(U6DError, match="bad.u6d"):
        verify_bundle(tmp_path / "bad.u6d")


def test_missing_and_extra_members(tmp_path):
    src = _write(tmp_path / "a.u6d")
    _rewrite(src, tmp_path / "m.u6d", lambda n, d: None if n == "objects.json" else d)
    with pytest.raises(U6DError, match="objects.json is missing"):
        load_bundle(tmp_path / "m.u6d")
    _rewrite(src, tmp_path / "x.u6d", lambda n, d: d)
    with zipfile.ZipFile(tmp_path / "x.u6d", "a") as zf:
        zf.writestr("evil.txt", b"x")
    with pytest.raises(U6DError, match="does not list"):
        load_bundle(tmp_path / "x.u6d")


def test_not_a_bundle(tmp_path):
    (tmp_path / "t.u6d").write_bytes(_write(tmp_path / "a.u6d").read_bytes()[:500])
    with pytest.raises(U6DError, match="t.u6d.*(not a u6d bundle|cannot be read|missing)"):
        load_bundle(tmp_path / "t.u6d")
    (tmp_path / "n.u6d").write_text("hello")
    with pytest.raises(U6DError, match="not a u6d bundle"):
        load_bundle(tmp_path / "n.u6d")
    with pytest.raises(U6DError, match="not found"):
        load_bundle(tmp_path / "nope.u6d")
    with zipfile.ZipFile(tmp_path / "z.u6d", "w") as zf:
        zf.writestr("manifest.json", json.dumps({"format": "other"}))
    with pytest.raises(U6DError, match="lacks format"):
        load_bundle(tmp_path / "z.u6d")


def test_newer_format_version(tmp_path):
    src = _write(tmp_path / "a.u6d")

    def bump(name, data):
        if name == "manifest.json":
            m = json.loads(data)
            m["format_version"] = FORMAT_VERSION + 1
            data = json.dumps(m).encode()
        return data

    _rewrite(src, tmp_path / "new.u6d", bump)
    with pytest.raises(U6DError, match="newer.*upgrade"):
        load_bundle(tmp_path / "new.u6d")


def test_failed_write_leaves_old_file_and_no_temp(tmp_path):
    good = _write(tmp_path / "a.u6d").read_bytes()
    objects, gt, images = _tables()
    with pytest.raises(U6DError, match="not JSON-serialisable"):
        write_bundle(
            tmp_path / "a.u6d",
            objects=objects,
            gt=gt,
            images=images,
            manifest={"split": "toy", "bad": object()},
        )
    assert (tmp_path / "a.u6d").read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.u6d"]


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda o, g, i: (o, _gt_with(g, obj=99), i), "no model"),
        (lambda o, g, i: ({**o, 1: _obj_with(o[1], points=None)}, g, i), "no evaluation points"),
        (lambda o, g, i: ({**o, 1: _obj_with(o[1], diameter_m=float("nan"))}, g, i), "diameter"),
        (lambda o, g, i: (o, _gt_with(g, t_nan=True), i), "NaN"),
        (lambda o, g, i: (o, _gt_with(g, scene=77), i), "no entry in the images table"),
    ],
)
def test_invalid_content_rejected(tmp_path, change, message):
    objects, gt, images = change(*_tables())
    with pytest.raises(U6DError, match=message):
        write_bundle(
            tmp_path / "a.u6d", objects=objects, gt=gt, images=images, manifest={"split": "toy"}
        )
    assert not list(tmp_path.iterdir())


def _gt_with(g, obj=None, t_nan=False, scene=None):
    obj_id = g.obj_id.copy()
    t = g.t_m.copy()
    sc = g.scene_id.copy()
    if obj is not None:
        obj_id[0] = obj
    if t_nan:
        t[2, 1] = np.nan
    if scene is not None:
        sc[0] = scene
    return GTTable(sc, g.im_id, obj_id, g.R, t, g.visib_fract)


def _obj_with(o, **kw):
    from dataclasses import replace

    return replace(o, **kw)


def test_bad_split_name(tmp_path):
    objects, gt, images = _tables()
    with pytest.raises(U6DError, match="plain name"):
        write_bundle(
            tmp_path / "a.u6d", objects=objects, gt=gt, images=images, manifest={"split": "../etc"}
        )


def test_register_and_find(tmp_path, monkeypatch):
    monkeypatch.setenv("U6D_DATA", str(tmp_path / "data"))
    src = _write(tmp_path / "a.u6d")
    with pytest.raises(U6DError, match=r"split 'toy'.*registered: none.*--bundle"):
        find_bundle("toy")
    dest = register_bundle(src)
    assert dest == tmp_path / "data" / "bundles" / "toy.u6d"
    assert dest.read_bytes() == src.read_bytes()
    assert find_bundle("toy") == dest
    register_bundle(src, name="other")
    assert sorted(list_bundles()) == ["other", "toy"]
    with pytest.raises(U6DError, match=r"registered: other, toy"):
        find_bundle("novel")
    # an explicit data_dir wins over the environment
    assert find_bundle("toy", tmp_path / "data") == dest
    with pytest.raises(U6DError):
        find_bundle("toy", tmp_path / "elsewhere")


def test_register_refuses_corrupt(tmp_path):
    src = _write(tmp_path / "a.u6d")
    _rewrite(
        src, tmp_path / "bad.u6d", lambda n, d: d[:-1] + b"\0" if n == "points/000001.npy" else d
    )
    with pytest.raises(U6DError, match="points/000001.npy"):
        register_bundle(tmp_path / "bad.u6d", tmp_path / "data")
    assert not (tmp_path / "data" / "bundles" / "toy.u6d").exists()


@settings(max_examples=25, deadline=None)
@given(
    n_img=st.integers(1, 6),
    n_gt=st.integers(0, 12),
    n_pts=st.integers(1, 40),
    seed=st.integers(0, 2**31 - 1),
)
def test_round_trip_law(tmp_path_factory, n_img, n_gt, n_pts, seed):
    """write -> load gives back every array bit for bit, and the bytes depend only on content."""
    from u6d_bench.geometry.transforms import random_rotations

    rng = np.random.default_rng(seed)
    keys = rng.choice(1000, size=n_img, replace=False)
    sc, im = keys // 10, keys % 10
    images = ImageTable(
        sc,
        im,
        rng.normal(size=(n_img, 3, 3)),
        rng.integers(1, 4000, n_img),
        rng.integers(1, 4000, n_img),
    )
    pick = rng.integers(0, n_img, n_gt)
    ids = rng.choice([3, 7, 11], n_gt)
    vf = np.where(rng.random(n_gt) < 0.3, np.nan, rng.random(n_gt))
    gt = GTTable(
        sc[pick], im[pick], ids, random_rotations(n_gt, rng), rng.normal(size=(n_gt, 3)), vf
    )
    objects = {
        i: ObjectModel(
            i,
            name=f"o{i}",
            points=rng.normal(size=(n_pts, 3)),
            diameter_m=rng.uniform(0.01, 1),
            box_diagonal_m=rng.uniform(0.01, 1),
        )
        for i in (3, 7, 11)
    }
    d = tmp_path_factory.mktemp("law")
    a = write_bundle(d / "a.u6d", objects=objects, gt=gt, images=images, manifest={"split": "s"})
    # the same content in another order gives the same bytes
    perm = rng.permutation(n_gt)
    gt2 = GTTable(
        gt.scene_id[perm],
        gt.im_id[perm],
        gt.obj_id[perm],
        gt.R[perm],
        gt.t_m[perm],
        gt.visib_fract[perm],
    )
    b = write_bundle(
        d / "b.u6d",
        objects=dict(reversed(list(objects.items()))),
        gt=gt2,
        images=images,
        manifest={"split": "s"},
    )
    if len(np.unique(np.stack([gt.scene_id, gt.im_id, gt.obj_id], 1), axis=0)) == n_gt:
        assert a.read_bytes() == b.read_bytes()  # ties (same key twice) may swap rows
    got = load_bundle(a)
    order = np.lexsort((gt.obj_id, gt.im_id, gt.scene_id), axis=0)
    if len(np.unique(np.stack([gt.scene_id, gt.im_id, gt.obj_id], 1), axis=0)) == n_gt:
        assert np.array_equal(got.gt.R, gt.R[order]) and np.array_equal(got.gt.t_m, gt.t_m[order])
        assert np.array_equal(got.gt.visib_fract, gt.visib_fract[order], equal_nan=True)
    assert len(got.gt) == n_gt and len(got.images) == n_img
    oi = np.lexsort((im, sc))
    assert np.array_equal(got.images.K, images.K[oi])
    for i, o in objects.items():
        assert np.array_equal(got.objects[i].points, o.points)
        assert got.objects[i].diameter_m == o.diameter_m


def test_unwritable_targets(tmp_path):
    objects, gt, images = _tables()
    kw = dict(objects=objects, gt=gt, images=images, manifest={"split": "toy"})
    with pytest.raises(U6DError, match="output folder does not exist"):
        write_bundle(tmp_path / "no" / "a.u6d", **kw)
    (tmp_path / "dir.u6d").mkdir()
    with pytest.raises(U6DError, match="cannot write bundle"):
        write_bundle(tmp_path / "dir.u6d", **kw)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.u6d"]
