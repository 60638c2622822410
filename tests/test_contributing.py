"""CONTRIBUTING.md's how-to steps name files and functions that exist where it says.

Issue 25 found "``dataset_kinds()`` in ``datasets/base.py``" (it lives in
``datasets/registry.py``): each numbered step that names functions ``f()`` and module
paths must have every function defined in one of those modules, and every path must exist.
"""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STEP = re.compile(r"^\d+\. ", re.M)


def _steps() -> list[str]:
    text = (REPO / "CONTRIBUTING.md").read_text(encoding="utf-8")
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    starts = [m.start() for m in STEP.finditer(text)]
    return [text[a:b].split("\n\n")[0] for a, b in zip(starts, [*starts[1:], len(text)])]


def test_named_paths_exist():
    paths = {p for s in _steps() for p in re.findall(r"`(u6d_bench/[\w/]+\.py)`", s)}
    assert paths and not sorted(p for p in paths if not (REPO / p).is_file())


def test_named_functions_are_in_the_named_modules():
    checked = 0
    for step in _steps():
        paths = re.findall(r"`(u6d_bench/[\w/]+\.py)`", step)
        funcs = re.findall(r"`(\w+)\(\)`", step)
        if not paths or not funcs:
            continue
        sources = [(REPO / p).read_text(encoding="utf-8") for p in paths if (REPO / p).is_file()]
        for f in funcs:
            assert any(re.search(rf"^def {f}\(", src, re.M) for src in sources), (
                f"CONTRIBUTING.md: {f}() is in none of {paths}: {step[:80]!r}")
            checked += 1
    assert checked >= 3  # dataset_kinds, open_dataset, dataset_for_bundle at least
