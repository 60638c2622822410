"""Fixtures shared by several test folders.

- ``lmo_bundle``: the small real LM-O bundle of tests/evaluation/lmo.py (one per session).
- ``dataset_tree``, ``dataset_copy``, ``dataset_bundle``: the miniature dataset trees named in
  tests/datasets/_dataset_trees.py (``TREES``). A test module picks its tree with a module
  variable, ``DATASET_TREE = "bop"``, or a test with
  ``@pytest.mark.parametrize("dataset_tree", ["bop"], indirect=True)``; the tree's name is
  then part of the test id (``test_x[bop]``).
- ``hermetic_specs``: a private $U6D_DATA and only the package's own symmetry specs.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


class Tree:
    """A built miniature tree; unpacks as ``root, truth = tree``.

    Attributes
    ----------
    root : Path
        The tree's folder.
    truth : object
        What its builder returned (poses by frame; None for the synthetic trees, whose
        truth is in the tree).
    name : str
        Its name in ``TREES``.
    """

    def __init__(self, root: Path, truth: object, name: str):
        self.root, self.truth, self.name = root, truth, name

    def __iter__(self):
        return iter((self.root, self.truth))


def pytest_generate_tests(metafunc):
    """Give every test of a module with ``DATASET_TREE`` that tree, unless it picks its own."""
    if "dataset_tree" not in metafunc.fixturenames:
        return
    for mark in metafunc.definition.iter_markers("parametrize"):
        names = mark.args[0] if mark.args else mark.kwargs.get("argnames", "")
        if "dataset_tree" in (names.replace(" ", "").split(",") if isinstance(names, str)
                              else names):
            return
    name = getattr(metafunc.module, "DATASET_TREE", None)
    if name is None:
        raise pytest.UsageError(
            f"{metafunc.definition.nodeid} uses dataset_tree: set DATASET_TREE in its module "
            "or parametrise dataset_tree indirectly")
    metafunc.parametrize("dataset_tree", [name], indirect=True)


def _recipe(name: str):
    from tests.datasets._dataset_trees import TREES

    if name not in TREES:
        raise pytest.UsageError(f"no dataset tree {name!r}; known: {', '.join(TREES)}")
    return TREES[name]


@pytest.fixture(scope="module")
def dataset_tree(request, tmp_path_factory) -> Tree:
    """The tree named by the parameter, built once per module (tests must not change it:
    ``dataset_copy`` gives a private copy)."""
    recipe = _recipe(request.param)
    folder = tmp_path_factory.mktemp(request.param)
    root = folder / recipe.leaf if recipe.leaf else folder
    return Tree(root, recipe.make(root), request.param)


@pytest.fixture()
def dataset_copy(dataset_tree, tmp_path) -> Tree:
    """A copy of ``dataset_tree`` under ``tmp_path`` that the test may change."""
    dst = tmp_path / _recipe(dataset_tree.name).copy_as
    shutil.copytree(dataset_tree.root, dst)
    return Tree(dst, dataset_tree.truth, dataset_tree.name)


@pytest.fixture(scope="module")
def dataset_bundle(dataset_tree):
    """The bundle of ``dataset_tree`` (the recipe's ``build_bundle`` arguments), written next
    to the tree; built once per module."""
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle

    recipe = _recipe(dataset_tree.name)
    kw = dict(recipe.bundle)
    path = dataset_tree.root.parent / kw.pop("name")
    return build_bundle(open_dataset(recipe.kind, dataset_tree.root), path, **kw)


@pytest.fixture(scope="session")
def lmo_bundle():
    """LM-O scene 2, objects 1 (ape) and 11 (glue), with the raw BOP tables."""
    from tests.evaluation.lmo import cached_lmo_bundle

    return cached_lmo_bundle()


@pytest.fixture()
def hermetic_specs(tmp_path_factory, monkeypatch):
    """A private $U6D_DATA, and no reviewed specs from the checkout's symmetry_specs/ (those
    change as annotations land): only the first spec search folder is searched."""
    import u6d_bench.datasets.build as build

    monkeypatch.setenv("U6D_DATA", str(tmp_path_factory.mktemp("u6d_data")))
    real = build.spec_search_dirs
    monkeypatch.setattr(build, "spec_search_dirs", lambda name: real(name)[:1])
