"""The builder warns about a model whose size is implausible in its stated unit."""

import warnings

import pytest
import trimesh

from u6d_bench.datasets.build import evaluation_object
from u6d_bench.errors import U6DWarning
from u6d_bench.records import ObjectModel
from u6d_bench.symmetry.spec import SymmetrySpec


def _obj(tmp_path, extents, units):
    path = tmp_path / "obj.ply"
    trimesh.creation.box(extents=extents).export(path)
    return ObjectModel(obj_id=3, name="part", mesh_path=path, units=units)


def test_a_3_6_mm_part_in_a_metre_dataset_is_named(tmp_path):
    obj = _obj(tmp_path, (3.0, 1.5, 1.0), "m")  # 3.5 m across: inside the hard 5 m limit
    with pytest.warns(U6DWarning, match=r"object 3 \(part\).*likely in millimetres"):
        out = evaluation_object(obj, SymmetrySpec.none(), n_points=200, seed=0,
                                use_vertices=False, check_spec=False)
    assert out.diameter_m == pytest.approx(3.5, rel=0.01)  # data unchanged, only warned


def test_a_plausible_model_builds_quietly(tmp_path):
    obj = _obj(tmp_path, (120.0, 60.0, 30.0), "mm")
    with warnings.catch_warnings():
        warnings.simplefilter("error", U6DWarning)
        evaluation_object(obj, SymmetrySpec.none(), n_points=200, seed=0, use_vertices=False,
                          check_spec=False)
