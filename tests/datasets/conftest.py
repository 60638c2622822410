"""Shared set-up of the dataset tests: keep them hermetic (tests/conftest.py's
``hermetic_specs``: a private $U6D_DATA, and no reviewed specs from the checkout's
symmetry_specs/, which change as annotations land), unless a test asks for them.
"""

from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parent


@pytest.fixture(autouse=True)
def _hermetic_specs(request):
    if Path(str(request.fspath)).resolve().parent == _HERE:
        request.getfixturevalue("hermetic_specs")
    # tests/datasets/synth/ keeps its own environment
