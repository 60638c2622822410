"""Translations in the wrong unit (cm, dm, um) are named, with the factor that fixes them."""

import numpy as np
import pytest

from u6d_bench.geometry.units import likely_unit, mesh_unit_warning
from u6d_bench.records import ResultTable
from u6d_bench.results import validate_file, write_results


def gt_results(bundle, scale=1.0):
    gt = bundle.gt
    n = len(gt)
    return ResultTable(scene_id=gt.scene_id, im_id=gt.im_id, obj_id=gt.obj_id,
                       score=np.ones(n), R=gt.R, t_m=gt.t_m * scale, time_s=np.full(n, 0.1),
                       line=np.zeros(n, np.int64))


@pytest.mark.parametrize("scale, unit, factor", [(0.1, "centimetres", "10"),
                                                 (0.01, "decimetres", "100"),
                                                 (1000.0, "micrometres", "1/1000")])
def test_wrong_unit_is_a_warning_naming_unit_and_factor(tmp_path, lmo_bundle, scale, unit,
                                                         factor):
    write_results(tmp_path / "r.csv", gt_results(lmo_bundle, scale))
    rep = validate_file(tmp_path / "r.csv", bundle=lmo_bundle)
    found = [w for w in rep.warnings if w.kind == "t_units"]
    assert rep.ok and len(found) == 1, rep.format()
    assert unit in found[0].message and f"multiply t by {factor} " in found[0].fix
    assert "--units-ok" in found[0].fix


def test_millimetres_and_slightly_wrong_estimates_pass(tmp_path, lmo_bundle):
    for scale in (1.0, 0.7, 1.6):  # estimates may be off, never by a power of ten
        write_results(tmp_path / "r.csv", gt_results(lmo_bundle, scale))
        rep = validate_file(tmp_path / "r.csv", bundle=lmo_bundle)
        assert not [w for w in rep.warnings if w.kind == "t_units"], scale
    # without a split there is nothing to compare with: no guess
    write_results(tmp_path / "r.csv", gt_results(lmo_bundle, 0.1))
    assert not [w for w in validate_file(tmp_path / "r.csv").warnings if w.kind == "t_units"]


def test_metres_stay_a_whole_file_error(tmp_path, lmo_bundle):
    write_results(tmp_path / "r.csv", gt_results(lmo_bundle, 0.001))
    rep = validate_file(tmp_path / "r.csv", bundle=lmo_bundle)
    assert rep.fatal and [e.kind for e in rep.errors] == ["t_metres"]


def test_likely_unit():
    g = likely_unit(65.0, "mm", (0.3, 3.0), candidates=("cm", "m"))
    assert g.unit == "cm" and g.factor == pytest.approx(10) and g.value_m == pytest.approx(0.65)
    assert likely_unit(650.0, "mm", (0.3, 3.0)) is None          # plausible as read
    assert likely_unit(1e-9, "mm", (0.3, 3.0)) is None           # nothing fits: no guess
    assert likely_unit(float("nan"), "mm", (0.3, 3.0)) is None
    assert "centimetres (x10 to millimetres)" == g.describe()


def test_mesh_unit_warning_names_a_3_6_mm_part_read_as_3_6_m():
    msg = mesh_unit_warning(3.6, "m")
    assert "millimetres (x1/1000 to metres)" in msg and "3.6 mm" in msg
    assert "--units mm" in msg
    assert mesh_unit_warning(0.2, "m") is None and mesh_unit_warning(0.2, "mm") is None
    assert "check --units" in mesh_unit_warning(3.6, "m", given=True)
