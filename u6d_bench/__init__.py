"""u6d-bench: benchmark toolkit for unseen-object 6D pose estimation.

The metric core (``u6d_bench.metrics``) is pure functions over numpy arrays; the
symmetry type (``u6d_bench.symmetry.SymmetrySpec``) describes an object's pose
ambiguity; datasets, results, evaluation, baselines and the leaderboard build on them.

The notebook API (:mod:`u6d_bench.api`, imported on first use so that ``import u6d_bench``
stays light)::

    from u6d_bench import evaluate, load_bundle
    scores = evaluate("results.csv", load_bundle("novel"))
    scores.auc("IADD"), scores.per_object("ADD-S"), scores.to_frame()
"""

from importlib import import_module as _import_module
from importlib.metadata import PackageNotFoundError as _NotFound
from importlib.metadata import version as _version

try:
    #: The one version: the installed distribution's (pyproject.toml's ``version``).
    __version__ = _version("u6d-bench")
except _NotFound:  # a source tree on sys.path without an install
    __version__ = "0+unknown"

from u6d_bench.errors import U6DError, U6DWarning  # noqa: E402

_API = ("evaluate", "load_bundle")

__all__ = ["U6DError", "U6DWarning", "__version__", *_API]


def __getattr__(name: str):
    # Lazy, and by name (not an import statement) so that the import-linter layers see
    # no edge from the package root, which every layer imports for __version__, upward.
    if name in _API:
        return getattr(_import_module("u6d_bench.api"), name)
    raise AttributeError(f"module 'u6d_bench' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API))
