"""Rotations read from files: one rule for the result validator and the dataset builder.

BOP's own GT-derived files carry rotations off orthonormal by up to ~1e-2: they warn with
the line and the deviation and are scored as the nearest rotation; only what is not a
rotation by any reading (det <= 0, deviation > 0.05, wrong count) is refused.
"""

import warnings

import numpy as np
import pytest

from u6d_bench.datasets import _io
from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.geometry import transforms
from u6d_bench.geometry.transforms import (
    orthonormalize,
    random_rotations,
    read_rotation_rule,
    rotation_deviation,
)
from u6d_bench.metrics import add, mssd
from u6d_bench.results import read_results, validate, validate_file
from u6d_bench.results.parse import HEADER
from u6d_bench.symmetry.spec import SymmetrySpec


def _write(tmp_path, Rs):
    rows = [f"1,{i},1,0.5,{' '.join(repr(float(x)) for x in R.ravel())},10 -20 {600 + i},0.3"
            for i, R in enumerate(Rs)]
    path = tmp_path / "r.csv"
    path.write_text("\n".join([HEADER] + rows) + "\n")
    return path


def _scaled(R, deviation):
    """R scaled so that |R^T R - I| = deviation (a uniformly stretched rotation)."""
    return R * np.sqrt(1.0 + deviation)


def test_one_rule_one_place():
    assert validate.ROTATION_TOL == transforms.ROTATION_MAX_DEVIATION
    assert _io.ROTATION_REPAIR_TOL == transforms.ROTATION_MAX_DEVIATION
    dev = np.array([0.0, 5e-6, 8e-3, 0.049, 0.06, 0.0, np.inf])
    det = np.array([1.0, 1.0, 1.01, 1.07, 1.09, -1.0, np.nan])
    refused, warned = read_rotation_rule(dev, det)
    assert refused.tolist() == [False, False, False, False, True, True, True]
    assert warned.tolist() == [False, False, True, True, False, False, False]


def test_row_off_by_8e_3_warns_with_line_and_deviation_and_scores_projected(tmp_path):
    Rs = random_rotations(4, 0)
    raw = _scaled(Rs[2], 8e-3)
    path = _write(tmp_path, [Rs[0], Rs[1], raw, Rs[3]])
    rep = validate_file(path)
    assert rep.ok, rep.format()
    (w,) = rep.warnings
    assert (w.line, w.kind, w.severity) == (4, "rotation_projected", "warning")
    assert "off orthonormal by 0.008" in w.message
    with pytest.warns(U6DWarning, match=r"1 rotation\(s\).*line 4"):
        table = read_results(path)
    np.testing.assert_allclose(table.R[2], orthonormalize(raw), atol=1e-12)
    np.testing.assert_allclose(table.R[2], Rs[2], atol=1e-9)  # uniform stretch: same rotation
    # The metrics see the projected rotation (they refuse the raw one).
    pts = np.random.default_rng(1).normal(size=(50, 3)) * 0.05
    t = table.t_m[2:3]
    got = add(table.R[2:3], t, Rs[2:3], t, pts)
    assert got[0] < 1e-9
    with pytest.raises(U6DError, match="not a rotation"):
        mssd(raw[None], t, Rs[2:3], t, pts, SymmetrySpec.none())


def test_rounding_is_silent(tmp_path):
    Rs = np.round(random_rotations(5, 3), 6)  # BOP writes 6 decimals
    assert rotation_deviation(Rs)[0].max() < transforms.ROTATION_ROUNDING_TOL
    rep = validate_file(_write(tmp_path, Rs))
    assert rep.ok and rep.warnings == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_results(tmp_path / "r.csv")


@pytest.mark.parametrize("what, kind", [("0.06", "not_rotation"), ("det<0", "reflection"),
                                        ("det<0 and 0.06", "not_rotation")])
def test_what_is_no_rotation_by_any_reading_is_refused(tmp_path, what, kind):
    Rs = random_rotations(3, 1)
    bad = Rs[1]
    if "det" in what:
        bad = -bad
    if "0.06" in what:
        bad = _scaled(bad, 0.06)
    rep = validate_file(_write(tmp_path, [Rs[0], bad, Rs[2]]))
    assert not rep.ok
    assert [(e.line, e.kind) for e in rep.errors] == [(3, kind)]
    with pytest.raises(U6DError) as e:
        read_results(tmp_path / "r.csv")
    assert e.value.line == 3


def test_builder_follows_the_same_rule(tmp_path):
    Rs = random_rotations(3, 2)
    ok = np.stack([Rs[0], _scaled(Rs[1], 8e-3), Rs[2]])
    R, err = _io.as_rotations(ok, path=tmp_path / "scene_gt.json", obj_ids=[1, 2, 3])
    assert err[1] == pytest.approx(8e-3, rel=1e-9)
    np.testing.assert_allclose(R[1], orthonormalize(ok[1]), atol=1e-12)
    np.testing.assert_array_equal(R[0], Rs[0])
    for bad in (_scaled(Rs[1], 0.06), -Rs[1]):
        with pytest.raises(U6DError, match="not a rotation") as e:
            _io.as_rotations(np.stack([Rs[0], bad, Rs[2]]), path=tmp_path / "scene_gt.json",
                             obj_ids=[1, 2, 3])
        assert "obj" in str(e.value) or e.value.obj == 2
