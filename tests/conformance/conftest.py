"""Fixtures of the conformance suite: the reference BOP toolkit, run as a subprocess."""

from __future__ import annotations

import pytest

from .toolkit import Toolkit, get_toolkit


@pytest.fixture(scope="session")
def bop_toolkit() -> Toolkit:
    """The reference toolkit; the test is skipped, with the reason, where it is absent."""
    found = get_toolkit()
    if isinstance(found, str):
        pytest.skip(found)
    return found
