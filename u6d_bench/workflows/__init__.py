"""Pipelines that join the library's layers (datasets, baselines, evaluation).

Each is a plain function the CLI (or a user's script) calls: :func:`run_demo` makes a
tiny synthetic benchmark, runs a baseline on it and scores it.
"""

from u6d_bench.workflows.demo import BANNER, run_demo

__all__ = ["BANNER", "run_demo"]
