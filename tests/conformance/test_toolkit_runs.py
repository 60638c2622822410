"""The harness itself: the toolkit's own code runs and returns its numbers."""

from __future__ import annotations

import numpy as np


def test_toolkit_add_on_a_known_offset(bop_toolkit):
    pts = np.random.default_rng(0).uniform(-50, 50, (200, 3))
    R = np.eye(3)
    out = bop_toolkit.call(
        """
        from bop_toolkit_lib import pose_error
        out["add"] = pose_error.add(inp["R"], inp["te"], inp["R"], inp["tg"], inp["pts"])
        """,
        R=R, te=np.array([[3.0], [0.0], [4.0]]), tg=np.zeros((3, 1)), pts=pts)
    assert abs(float(out["add"]) - 5.0) < 1e-12
