"""``u6d-bench build bop --dataset NAME``: the dataset name never comes silently from the
folder (issue 24).

The real LM-O tree of tests/data (with LM-O's own models_info.json, as BOP ships it) copied
into a folder named ``tree``, as a new user unpacks it: without ``--dataset`` the first
output line says the name and where it came from, a warning says there are no shipped
specs for 'tree' (listing the known datasets), and another that the tree looks like
'lmo'; with ``--dataset lmo`` the split is ``lmo-test``, the objects have LM-O's names and
the specs are the reviewed ``symmetry_specs/lmo`` (not models_info.json's).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from u6d_bench.cli.build import build
from u6d_bench.datasets.bundle import load_bundle

from ._dataset_trees import LMO

SPECS = Path(__file__).resolve().parents[2] / "symmetry_specs"


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("unpacked") / "tree"
    shutil.copytree(LMO, root)
    shutil.copy(SPECS / "lmo" / "models_info.json", root / "models" / "models_info.json")
    return root


def _build(tree: Path, out: Path, *extra: str):
    # the dataset tests are hermetic (only $U6D_DATA/symmetry_specs is searched): put the
    # shipped spec sets there
    data = Path(os.environ["U6D_DATA"]) / "symmetry_specs"
    for name in ("lmo", "ycbv"):
        if not (data / name).exists():
            shutil.copytree(SPECS / name, data / name)
    r = CliRunner().invoke(build, ["bop", str(tree), "-o", str(out), "--no-depth",
                                   "--no-masks", "--points", "200", *extra])
    assert r.exit_code == 0, r.output
    return r, load_bundle(out)


def test_folder_name_is_said_with_the_known_datasets_and_the_look_alike(tree, tmp_path):
    r, b = _build(tree, tmp_path / "t.u6d")
    first = r.output.splitlines()[0]
    assert first.startswith("dataset 'tree' (from the folder name 'tree'; --dataset NAME "
                            "sets it)"), first
    assert "warning: no shipped specs for 'tree'; known datasets: lmo, ycbv" in r.output
    assert ("warning: the tree looks like 'lmo' (same 8 objects and diameters as "
            "symmetry_specs/lmo): pass --dataset lmo") in r.output
    assert "looks like 'ycbv'" not in r.output
    assert b.split == "tree-test"
    assert b.objects[1].name == "obj_000001"  # no names for an unknown dataset
    sources = b.manifest["spec_sources"]
    assert all("models_info.json" in v and "symmetry_specs" not in v
               for v in sources.values()), sources


def test_dataset_flag_takes_the_shipped_names_and_specs(tree, tmp_path):
    r, b = _build(tree, tmp_path / "l.u6d", "--dataset", "lmo")
    assert r.output.splitlines()[0].startswith("dataset 'lmo' (from --dataset)")
    assert "no shipped specs" not in r.output and "looks like" not in r.output
    assert b.split == "lmo-test"
    assert b.objects[1].name == "ape" and b.objects[10].name == "eggbox"
    sources = b.manifest["spec_sources"]
    assert all("symmetry_specs" in v and "lmo" in v for v in sources.values()), sources
    assert "--dataset lmo" in b.manifest["command"]


def test_dataset_flag_refused_for_kinds_with_a_fixed_dataset(tmp_path):
    r = CliRunner().invoke(build, ["ycbv", str(tmp_path), "-o", str(tmp_path / "y.u6d"),
                                   "--dataset", "lmo"])
    assert r.exit_code != 0
    assert "--dataset is for BOP-layout trees, not ycbv" in r.output
