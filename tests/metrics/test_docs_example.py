"""docs/metrics.md's worked example (IADD against ADD-S, issue 25 §6): the quoted
figures are what the metrics give."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from u6d_bench.geometry.mesh import diameter
from u6d_bench.geometry.transforms import rotation_about_axis
from u6d_bench.metrics import add, add_s, iadd
from u6d_bench.symmetry import SymmetrySpec

DOC = Path(__file__).resolve().parents[2] / "docs" / "metrics.md"


def _section() -> str:
    text = DOC.read_text(encoding="utf-8")
    return text.split("## IADD against ADD-S", 1)[1].split("\n## ", 1)[0]


def test_the_mug_example_quotes_what_the_metrics_give():
    body = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=128)  # metres
    handle = trimesh.creation.box((0.03, 0.012, 0.04))
    handle.apply_translation((0.05, 0.0, 0.0))
    mug = trimesh.util.concatenate([body, handle])
    points, _ = trimesh.sample.sample_surface_even(mug, 2000, seed=0)
    R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.6]])
    R_e = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]  # handle turned away
    mm = {
        "ADD": 1000 * add(R_e, t_g, R_g, t_g, points)[0],
        "ADD-S": 1000 * add_s(R_e, t_g, R_g, t_g, points)[0],
        "IADD": 1000 * iadd(R_e, t_g, R_g, t_g, points, SymmetrySpec.none())[0],
    }
    d = 1000 * diameter(points)
    doc = _section()
    assert f"diameter {d:.1f} mm" in doc and f"({0.1 * d:.1f} mm)" in doc
    for name, value in mm.items():
        row = re.search(rf"^\| {re.escape(name)} \| ([\d.]+) mm \| (\S+)", doc, re.M)
        assert row, name
        assert float(row.group(1)) == pytest.approx(value, abs=0.06), name
        assert (row.group(2).strip("*:") == "yes") == (value < 0.1 * d), name
    # the can without a handle: the turn is a symmetry, IADD forgives it
    can = SymmetrySpec(axis=np.array([0.0, 0.0, 1.0]), axis_point=np.zeros(3))
    bp, _ = trimesh.sample.sample_surface_even(body, 2000, seed=0)
    assert can.group_name == "C-inf" and iadd(R_e, t_g, R_g, t_g, bp, can)[0] < 5e-5
    assert f"(ADD {1000 * add(R_e, t_g, R_g, t_g, bp)[0]:.1f} mm)" in doc
