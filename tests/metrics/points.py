"""The shipped evaluation points of three real models (tests/data/metrics/, 1000 each)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data" / "metrics"


def load_points(name: str) -> np.ndarray:
    """Shipped evaluation points of model ``name``, shape (1000, 3), in metres."""
    return np.loadtxt(DATA / f"{name}_1000pts_mm.txt") / 1000.0
