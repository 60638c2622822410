"""scores.json is byte-identical to the files written before the issue-15 refactor.

See :mod:`tests.evaluation.golden` for the inputs, what is normalised and how to
regenerate after a deliberate change of numbers.
"""

from __future__ import annotations

import pytest

from tests.evaluation.golden import CASES, GOLDEN, score_case


@pytest.fixture(scope="module")
def bundles():
    return {}


@pytest.mark.parametrize("name", list(CASES))
def test_scores_json_unchanged(name, bundles, tmp_path_factory):
    expected = (GOLDEN / f"{name}.scores.json").read_text()
    got = score_case(name, tmp_path_factory.mktemp(name), bundles)
    assert got == expected, (
        f"scores.json of {name!r} changed; if deliberate, regenerate with "
        "`python -m tests.evaluation.golden --write` and say why")
