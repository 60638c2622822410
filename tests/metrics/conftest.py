"""Shared fixtures for the metric tests: shipped models, symmetry specs, random poses."""

from __future__ import annotations

import numpy as np
import pytest

from tests.metrics.points import load_points  # the metric tests import it from here too
from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis
from u6d_bench.symmetry.spec import SymmetrySpec

#: BOP models_info.json symmetries of LM-O eggbox (10) and glue (11), mm (facts file, s. 4).
EGGBOX_BOP = [-0.999964, -0.00333777, -0.0077452, 0.232611, 0.00321462, -0.999869, 0.0158593,
              0.694388, -0.00779712, 0.0158338, 0.999844, -0.0792063, 0, 0, 0, 1]
GLUE_BOP = [-0.999633, 0.026679, 0.00479336, -0.262139, -0.0266744, -0.999644, 0.00100504,
            -0.197966, 0.00481847, 0.000876815, 0.999988, 0.0321652, 0, 0, 0, 1]


@pytest.fixture(scope="session")
def eggbox():
    return load_points("lmo_obj_000010_eggbox")


@pytest.fixture(scope="session")
def glue():
    return load_points("lmo_obj_000011_glue")


@pytest.fixture(scope="session")
def can():
    return load_points("ycbv_005_tomato_soup_can")


def can_specs(points):
    """A continuous axis (z through the box centre) with and without the 180 degree flip."""
    c = 0.5 * (points.max(axis=0) + points.min(axis=0))
    flip = np.eye(4)
    flip[:3, :3] = rotation_about_axis([1.0, 0.0, 0.0], np.pi)
    flip[:3, 3] = c - flip[:3, :3] @ c
    return (
        SymmetrySpec.continuous([0, 0, 1], c),
        SymmetrySpec.continuous([0, 0, 1], c, discrete=[flip]),
    )


def random_pairs(B, rng, *, rot_sigma=0.2, t_sigma=0.01, spread=True):
    """(R_e, t_e, R_g, t_g): random GT poses and estimates at mixed noise levels."""
    rng = np.random.default_rng(rng)
    R_g = random_rotations(B, rng)
    t_g = rng.normal(size=(B, 3)) * 0.1 + [0.0, 0.0, 0.8]
    scale = rng.choice([0.05, 0.3, 1.0, 4.0], size=B) if spread else np.ones(B)
    dR = rotation_about_axis(rng.normal(size=(B, 3)), rng.normal(size=B) * rot_sigma * scale)
    R_e = dR @ R_g
    t_e = t_g + rng.normal(size=(B, 3)) * t_sigma * scale[:, None]
    return R_e, t_e, R_g, t_g
