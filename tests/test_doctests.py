"""The numpydoc ``Examples`` of metrics, symmetry, evaluation and the notebook API, run as
doctests (``pytest --doctest-modules`` would not find them: testpaths is tests/ and the
import mode is importlib, so they are collected here, one test per module)."""

import doctest
import importlib
import inspect
import pkgutil

import pytest

import u6d_bench.evaluation
import u6d_bench.metrics
import u6d_bench.symmetry

PACKAGES = [u6d_bench.metrics, u6d_bench.symmetry, u6d_bench.evaluation]


def public_modules():
    names = ["u6d_bench.api"]
    for pkg in PACKAGES:
        names.append(pkg.__name__)
        for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if not any(part.startswith("_") for part in m.name.split(".")):
                names.append(m.name)
    return names


MODULES = public_modules()
FLAGS = doctest.ELLIPSIS


@pytest.mark.parametrize("name", MODULES)
def test_examples_in_docstrings_run(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    tests = [t for t in finder.find(module, name) if t.examples]
    for t in tests:
        runner.run(t, out=lambda s: print(s, end=""))
    res = runner.summarize(verbose=False)
    assert res.failed == 0, f"{res.failed} of {res.attempted} examples failed in {name}"


def _has_examples(obj) -> bool:
    return "Examples\n" in (inspect.getdoc(obj) or "")


def test_every_public_function_has_examples():
    """The public calls of the three packages each show how they are used."""
    from u6d_bench.api import evaluate
    from u6d_bench.evaluation import evaluate as ev
    from u6d_bench.evaluation import score_results
    from u6d_bench.evaluation.evaluate import metric_key
    from u6d_bench.metrics import auc
    from u6d_bench.symmetry import SymmetrySpec

    public = [getattr(u6d_bench.metrics, n) for n in u6d_bench.metrics.__all__
              if inspect.isfunction(getattr(u6d_bench.metrics, n))]
    public += [auc.relative_auc, auc.absolute_auc, auc.vocap, auc.auc_thresholds]
    public += [ev, score_results, metric_key, evaluate, u6d_bench.evaluation.Scores]
    public += [getattr(SymmetrySpec, n) for n in (
        "none", "finite", "continuous", "sphere", "elements", "is_close", "from_bop",
        "to_bop", "from_yaml", "to_yaml", "from_authors", "to_authors")]
    missing = [getattr(f, "__qualname__", str(f)) for f in public if not _has_examples(f)]
    assert not missing, f"no Examples section: {missing}"
    assert len(MODULES) >= 10
