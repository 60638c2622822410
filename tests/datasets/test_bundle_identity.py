"""A bundle's id covers its content only: the same tree built from two folders into two
file names has the same id and byte-identical content; provenance stays outside it."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import zipfile

import pytest
from click.testing import CliRunner

from tests.datasets._dataset_trees import make_bop
from u6d_bench.cli.bench import main
from u6d_bench.datasets.bundle import (
    MANIFEST,
    PROVENANCE,
    bundle_id,
    load_bundle,
    sha256_file,
    verify_bundle,
)
from u6d_bench.errors import U6DError


@pytest.fixture(scope="module")
def trees(tmp_path_factory):
    """kind -> a small tree of that kind (made once)."""
    from u6d_bench.datasets.synth import make_synthetic

    d = tmp_path_factory.mktemp("trees")
    make_bop(d / "lmo")
    return {
        "synthetic": make_synthetic(d / "synth", preset="tiny", scenes=1, frames=1),
        "bop": d / "lmo",
    }


def _build(kind, root, out, *extra):
    r = CliRunner().invoke(main, ["build", kind, str(root), "-o", str(out),
                                  "--assume-asymmetric", "--points", "200", *map(str, extra)])
    assert r.exit_code == 0, r.output
    return out


def _members(path):
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


@pytest.mark.parametrize("kind", ["synthetic", "bop"])
def test_same_tree_from_two_folders_into_two_names_has_one_id(kind, trees, tmp_path):
    # a BOP tree's own folder name is its dataset's name (lmo, tless: BOP's convention, and
    # VSD's delta and BOP24's caps follow it), so only the folders above it differ
    name = trees[kind].name
    a_root, b_root = tmp_path / "alice" / name, tmp_path / "bob" / "elsewhere" / name
    shutil.copytree(trees[kind], a_root)
    shutil.copytree(trees[kind], b_root)
    (tmp_path / "out").mkdir()
    a = _build(kind, a_root, tmp_path / "a.u6d")
    b = _build(kind, b_root, tmp_path / "out" / "other-name.u6d")
    ma, mb = _members(a), _members(b)
    assert set(ma) == set(mb)
    # every hashed member byte-identical (the manifest too); only the provenance differs
    for name in ma:
        if name != PROVENANCE:
            assert ma[name] == mb[name], name
    pa, pb = json.loads(ma[PROVENANCE]), json.loads(mb[PROVENANCE])
    assert pa["source_root"] == str(a_root.resolve()) != pb["source_root"]
    assert str(a_root) in pa["command"] and str(b_root) not in pa["command"]
    assert a.read_bytes() != b.read_bytes()  # the files differ, as provenance says
    # the id: sha256 of manifest.json, the same from load, verify and info
    ba, bb = load_bundle(a), load_bundle(b)
    want = hashlib.sha256(ma[MANIFEST]).hexdigest()
    assert ba.sha256 == bb.sha256 == bundle_id(a) == bundle_id(b) == want
    assert want != sha256_file(a)
    man = json.loads(ma[MANIFEST])
    assert not {"command", "source_root", "package_version", "spec_sources"} & set(man)
    assert PROVENANCE not in man["members"]
    if kind == "synthetic":  # depth and BOP tables are content too
        assert any(n.startswith("vsd/depth/") for n in man["members"])
        assert any(n.startswith("bop/") for n in man["members"])
    # provenance is still readable through the manifest, as before
    assert ba.manifest.get("source_root") == str(a_root.resolve())
    assert ba.manifest["command"] == pa["command"] and ba.manifest.command == pa["command"]
    assert verify_bundle(a)["source_root"] == pa["source_root"]
    runner = CliRunner()
    r = runner.invoke(main, ["verify", str(a), str(b)])
    assert r.exit_code == 0 and r.output.count(f"sha256 {want}") == 2, r.output
    r = runner.invoke(main, ["info", str(b)])
    assert r.exit_code == 0 and f"sha256   {want}  (content id" in r.output, r.output
    r = runner.invoke(main, ["info", "--json", str(a)])
    assert json.loads(r.output)["sha256"] == want


def test_content_changes_the_id_provenance_does_not(trees, tmp_path):
    a = _build("bop", trees["bop"], tmp_path / "a.u6d")
    b = _build("bop", trees["bop"], tmp_path / "b.u6d", "--seed", 1)  # other sample points
    assert bundle_id(a) != bundle_id(b)
    c = _build("bop", trees["bop"], tmp_path / "c.u6d", "--name", "renamed")
    assert bundle_id(c) != bundle_id(a)  # the split name is part of what a score names

    def rewrite(src, dst, change):
        with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
            for info in zin.infolist():
                zout.writestr(info, change(info.filename, zin.read(info.filename)))

    def edit_json(member, key, value):
        def change(name, data):
            if name != member:
                return data
            doc = json.loads(data)
            doc[key] = value
            return json.dumps(doc).encode()

        return change

    # editing the provenance leaves the id (and the verification) alone ...
    rewrite(a, tmp_path / "p.u6d", edit_json(PROVENANCE, "command", "something else"))
    assert bundle_id(tmp_path / "p.u6d") == bundle_id(a)
    assert load_bundle(tmp_path / "p.u6d").manifest["command"] == "something else"

    # ... a changed content member fails the checksums, a changed manifest changes the id
    def edit_points(name, data):
        return data[:-1] + bytes([data[-1] ^ 1]) if name.startswith("points/") else data

    rewrite(a, tmp_path / "x.u6d", edit_points)
    with pytest.raises(U6DError, match="points/.*does not match"):
        load_bundle(tmp_path / "x.u6d")

    rewrite(a, tmp_path / "m.u6d", edit_json(MANIFEST, "camera", "other"))
    assert bundle_id(tmp_path / "m.u6d") != bundle_id(a)


def test_a_bundle_written_before_content_ids_keeps_its_file_id(trees, tmp_path):
    a = _build("bop", trees["bop"], tmp_path / "a.u6d")
    old = tmp_path / "old.u6d"
    # the earlier layout: one manifest.json holding the provenance, no provenance.json
    with zipfile.ZipFile(a) as zin, zipfile.ZipFile(old, "w") as zout:
        man = json.loads(zin.read(MANIFEST))
        man.update(json.loads(zin.read(PROVENANCE)))
        del man["provenance_member"]
        zout.writestr(MANIFEST, json.dumps(man, sort_keys=True, indent=1))
        for name in man["members"]:
            zout.writestr(name, zin.read(name))
    b = load_bundle(old)
    assert b.sha256 == sha256_file(old) == bundle_id(old) != bundle_id(a)
    assert b.manifest.provenance == {} and b.manifest["command"] == man["command"]
    assert b.manifest.source_root == man["source_root"] and len(b.gt) == len(load_bundle(a).gt)
    r = CliRunner().invoke(main, ["info", str(old)])
    assert r.exit_code == 0 and f"sha256   {b.sha256}  (file sha256" in r.output, r.output
    r = CliRunner().invoke(main, ["verify", str(old)])
    assert r.exit_code == 0 and f"sha256 {b.sha256}" in r.output
    # a provenance.json that an old manifest does not name is an unlisted member
    with zipfile.ZipFile(old, "a") as zf:
        zf.writestr(PROVENANCE, b"{}")
    with pytest.raises(U6DError, match="does not list"):
        load_bundle(old)


def test_the_kinds_come_from_one_registry_that_base_does_not_import():
    import ast

    import u6d_bench.datasets.base as base

    # base.py imports no loader and the registry only lazily (its old names' re-export)
    tree = ast.parse(open(base.__file__, encoding="utf-8").read())
    lazy = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "__getattr__")
    inside = {id(n) for n in ast.walk(lazy)}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            names = {node.module, *(f"{node.module}.{a.name}" for a in node.names)}
            loaders = {f"u6d_bench.datasets.{m}" for m in ("bop", "graspnet", "ycbv", "synthetic")}
            assert not names & loaders, node.module
            if "u6d_bench.datasets.registry" in names:
                assert id(node) in inside
    # listing the kinds (the CLI's choices) imports no loader
    code = (
        "import sys\n"
        "import u6d_bench.cli.build as cb\n"
        "assert not [m for m in sys.modules if m.startswith('u6d_bench.datasets.') and "
        "m.rsplit('.', 1)[1] in ('bop', 'graspnet', 'ycbv', 'synthetic')], sorted(sys.modules)\n"
        "from u6d_bench.datasets import registry\n"
        "assert cb.KINDS == tuple(registry.KINDS) == ('graspnet', 'ycbv', 'bop', 'synthetic')\n"
        "from u6d_bench.datasets.base import dataset_kinds, open_dataset, dataset_for_bundle\n"
        "assert open_dataset is registry.open_dataset\n"
        "assert dataset_for_bundle is registry.dataset_for_bundle\n"
        "assert {k: c.kind for k, c in dataset_kinds().items()} == {k: k for k in cb.KINDS}\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]


def test_old_import_paths_of_the_moved_names():
    from u6d_bench.datasets import bundle, store
    from u6d_bench.datasets.bundle import Bundle, Manifest, find_bundle, register_bundle
    from u6d_bench.records import Bundle as B
    from u6d_bench.records import Manifest as M

    assert Bundle is B and Manifest is M
    assert find_bundle is store.find_bundle and register_bundle is store.register_bundle
    assert bundle.default_data_dir is store.default_data_dir
    assert bundle.list_bundles is store.list_bundles and bundle._bundles_dir is store._bundles_dir
    with pytest.raises(AttributeError):
        bundle.no_such_name  # noqa: B018


def test_a_plain_dict_manifest_still_works():
    from u6d_bench.datasets.examples import toy_bundle
    from u6d_bench.records import Manifest

    b = toy_bundle()
    assert isinstance(b.manifest, Manifest) and b.split == "toy"
    assert b.manifest.get("source") is None and dict(b.manifest) == {"split": "toy"}
    assert b.manifest == {"split": "toy"}
    m = Manifest(split="s", counts={"objects": 1})
    assert m["split"] == "s" and m.get("counts") == {"objects": 1} and "command" not in m
