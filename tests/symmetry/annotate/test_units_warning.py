"""A mesh whose size is implausible in the unit it is read in is named with its likely unit."""

import warnings

import pytest
import trimesh

from u6d_bench.errors import U6DWarning
from u6d_bench.symmetry.annotate import Options, annotate_file


def test_a_3_6_mm_part_read_as_3_6_m_is_warned_about(tmp_path):
    mesh = trimesh.creation.box(extents=(3.6, 1.0, 0.5))  # 3.9 file units: "auto" reads m
    path = tmp_path / "part.ply"
    mesh.export(path)
    with pytest.warns(U6DWarning, match=r"likely in millimetres .* pass --units mm"):
        a = annotate_file(path, Options(n_reference=2000, n_probes=200, time_budget=20))
    assert a.units == "m" and "WARNING" in a.units_note
    mesh = trimesh.creation.box(extents=(0.036, 0.01, 0.005))  # a 3.6 cm part in m: fine
    mesh.export(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", U6DWarning)
        a = annotate_file(path, Options(n_reference=2000, n_probes=200, time_budget=20))
    assert "WARNING" not in a.units_note
