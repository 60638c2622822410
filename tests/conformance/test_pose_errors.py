"""Per call: our pose errors and BOP symmetry sampling against the toolkit's own functions.

The toolkit (``pose_error``, ``misc.get_symmetry_transformations``) runs in its own
interpreter on the same inputs: decimated LM-O models (``tests/data/symmetry``, see its
SOURCES.md) with their BOP symmetries, and synthetic objects with continuous axes (with an
offset, with a flip, with a discrete rotation about the axis itself).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from u6d_bench.datasets.bop_tables import read_ply_vertices
from u6d_bench.geometry.transforms import random_rotations
from u6d_bench.metrics import add, add_s, mspd, mssd
from u6d_bench.metrics.bop_errors import mspd_set, mssd_set
from u6d_bench.metrics.rotation_translation import re, te
from u6d_bench.symmetry.formats import bop_symmetry_transformations
from u6d_bench.symmetry.spec import SymmetrySpec

DATA = Path(__file__).resolve().parents[1] / "data" / "symmetry"
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
#: LM-O models_info.json symmetries (mm) of eggbox (10) and glue (11).
EGGBOX = [-0.999964, -0.00333777, -0.0077452, 0.232611, 0.00321462, -0.999869, 0.0158593,
          0.694388, -0.00779712, 0.0158338, 0.999844, -0.0792063, 0, 0, 0, 1]
GLUE = [-0.999633, 0.026679, 0.00479336, -0.262139, -0.0266744, -0.999644, 0.00100504,
        -0.197966, 0.00481847, 0.000876815, 0.999988, 0.0321652, 0, 0, 0, 1]
HALF_TURN_Z = [-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
FLIP_X = [1, 0, 0, 0, 0, -1, 0, 30.0, 0, 0, -1, 0, 0, 0, 0, 1]

ENTRIES = {
    "none": {},
    "eggbox": {"symmetries_discrete": [EGGBOX]},
    "glue": {"symmetries_discrete": [GLUE]},
    "axis_offset": {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [-9.3, 15.0, 0]}]},
    # a discrete rotation about the continuous axis itself: BOP keeps it (2 x 315 = 630)
    "axis_with_own_half_turn": {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
                                "symmetries_discrete": [HALF_TURN_Z]},
    "axis_with_flip": {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 15.0, 0]}],
                       "symmetries_discrete": [FLIP_X]},
    "two_axes": {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]},
                                           {"axis": [1, 0, 0], "offset": [0, 0, 0]}]},
}
SYM_CODE = """
from bop_toolkit_lib import misc
import json
for name, entry in json.loads(inp["entries"]).items():
    syms = misc.get_symmetry_transformations(entry, 0.01)
    out["R_" + name] = np.array([s["R"] for s in syms])
    out["t_" + name] = np.array([np.asarray(s["t"]).reshape(3) for s in syms])
"""


def test_symmetry_sampling_equals_the_toolkits(bop_toolkit):
    import json

    ref = bop_toolkit.call(SYM_CODE, entries=json.dumps(ENTRIES))
    for name, entry in ENTRIES.items():
        R, t = bop_symmetry_transformations(entry, 0.01)
        assert R.shape == ref["R_" + name].shape, name
        np.testing.assert_allclose(R, ref["R_" + name], rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(t, ref["t_" + name], rtol=0, atol=1e-9, err_msg=name)
    assert len(bop_symmetry_transformations(ENTRIES["axis_with_own_half_turn"])[0]) == 630
    assert len(bop_symmetry_transformations(ENTRIES["axis_offset"])[0]) == 315


def _models() -> dict[str, np.ndarray]:
    import trimesh

    out = {n: read_ply_vertices(DATA / f"lmo_obj_0000{i}_{n}_decimated.ply")
           for i, n in (("01", "ape"), ("10", "eggbox"), ("11", "glue"))}
    cyl = trimesh.creation.cylinder(radius=30.0, height=90.0, sections=24)
    out["cylinder"] = np.asarray(cyl.vertices, np.float64) + [0.0, 15.0, 0.0]
    return out


def _poses(n, seed, pts):
    rng = np.random.default_rng(seed)
    R_g = random_rotations(n, seed)
    t_g = np.stack([rng.uniform(-80, 80, n), rng.uniform(-60, 60, n), rng.uniform(500, 900, n)], 1)
    ang = rng.uniform(0, 0.3, n)
    axis = rng.normal(size=(n, 3))
    from u6d_bench.geometry.transforms import rotation_about_axis

    R_e = rotation_about_axis(axis, ang) @ R_g
    t_e = t_g + rng.normal(scale=15.0, size=(n, 3))
    return R_e, t_e, R_g, t_g


POSE_CODE = """
from bop_toolkit_lib import pose_error, misc
import json
for case, entry in json.loads(inp["cases"]).items():
    syms = misc.get_symmetry_transformations(entry, 0.01)
    pts, K = inp["pts_" + case], inp["K"]
    for which in ("raw", "proper"):
        res = {k: [] for k in ("add", "adi", "mssd", "mspd", "re", "te", "proj")}
        for b in range(len(inp["R_e_" + case])):
            Re, te = inp["R_e_" + case][b], inp["t_e_" + case][b].reshape(3, 1)
            Rg, tg = inp["R_g_%s_%s" % (which, case)][b], inp["t_g_" + case][b].reshape(3, 1)
            res["add"].append(pose_error.add(Re, te, Rg, tg, pts))
            res["adi"].append(pose_error.adi(Re, te, Rg, tg, pts))
            res["mssd"].append(pose_error.mssd(Re, te, Rg, tg, pts, syms))
            res["mspd"].append(pose_error.mspd(Re, te, Rg, tg, K, pts, syms))
            res["re"].append(pose_error.re(Re, Rg))
            res["te"].append(pose_error.te(te, tg))
            res["proj"].append(pose_error.proj(Re, te, Rg, tg, K, pts))
        for k, v in res.items():
            out["%s_%s_%s" % (k, which, case)] = np.array(v)
"""

CASES = [("ape", "none"), ("eggbox", "eggbox"), ("glue", "glue"), ("cylinder", "axis_offset"),
         ("cylinder", "axis_with_own_half_turn"), ("cylinder", "axis_with_flip")]


@pytest.fixture(scope="module")
def pose_cases(bop_toolkit):
    """Poses per case and the toolkit's errors on them (one toolkit process for all)."""
    import json

    models = _models()
    inputs, cases, entries = {"K": K}, {}, {}
    for i, (model, sym) in enumerate(CASES):
        name = f"{model}-{sym}"
        R_e, t_e, R_g, t_g = _poses(6, i, models[model])
        # Raw GT matrices as BOP datasets store them: rounded, slightly off orthonormal.
        R_raw = R_g + np.random.default_rng(i).normal(scale=2e-3, size=R_g.shape)
        cases[name] = dict(pts=models[model], R_e=R_e, t_e=t_e, R_g=R_g, R_raw=R_raw, t_g=t_g,
                           sym=sym)
        entries[name] = ENTRIES[sym]
        inputs.update({f"pts_{name}": models[model], f"R_e_{name}": R_e, f"t_e_{name}": t_e,
                       f"R_g_proper_{name}": R_g, f"R_g_raw_{name}": R_raw,
                       f"t_g_{name}": t_g})
    ref = bop_toolkit.call(POSE_CODE, cases=json.dumps(entries), **inputs)
    return cases, ref


@pytest.mark.parametrize("model,sym", CASES)
def test_pose_errors_equal_the_toolkits(pose_cases, model, sym):
    cases, ref = pose_cases
    name = f"{model}-{sym}"
    c = cases[name]
    pts, R_e, t_e, R_g, R_raw, t_g = (c[k] for k in ("pts", "R_e", "t_e", "R_g", "R_raw", "t_g"))

    def r(k, which):
        return ref[f"{k}_{which}_{name}"]

    Rs, ts = bop_symmetry_transformations(ENTRIES[sym], 0.01)
    # The BOP modes' kernels, on the raw matrices: the toolkit's numbers.
    np.testing.assert_allclose(mssd_set(R_e, t_e, R_raw, t_g, pts, Rs, ts), r("mssd", "raw"),
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(mspd_set(R_e, t_e, R_raw, t_g, K, pts, Rs, ts),
                               r("mspd", "raw"), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(mssd_set(R_e, t_e, R_g, t_g, pts, Rs, ts), r("mssd", "proper"),
                               rtol=1e-12, atol=1e-9)
    # The default metrics (metres, proper rotations only) on the proper GT.
    m = pts / 1000.0
    np.testing.assert_allclose(add(R_e, t_e / 1000, R_g, t_g / 1000, m) * 1000,
                               r("add", "proper"), rtol=1e-10)
    np.testing.assert_allclose(add_s(R_e, t_e / 1000, R_g, t_g / 1000, m) * 1000,
                               r("adi", "proper"), rtol=1e-10)
    np.testing.assert_allclose(re(R_e, R_g), r("re", "proper"), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(te(R_e, t_e / 1000, R_g, t_g / 1000) * 1000, r("te", "proper"),
                               rtol=1e-12)
    if sym in ("none", "axis_offset", "axis_with_flip"):
        # A spec holds the same set when it folds nothing away (no discrete element about
        # its own axis, no 6-decimal rotation to re-orthonormalise).
        spec = SymmetrySpec.from_bop(ENTRIES[sym], obj=model)
        np.testing.assert_allclose(mssd(R_e, t_e / 1000, R_g, t_g / 1000, m, spec) * 1000,
                                   r("mssd", "proper"), rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(mspd(R_e, t_e / 1000, R_g, t_g / 1000, m, spec, K),
                                   r("mspd", "proper"), rtol=1e-10, atol=1e-9)


def test_vertices_are_read_as_the_toolkit_reads_them(bop_toolkit, tmp_path):
    """Binary and ASCII PLY: every vertex, same order, same float64 values."""
    import trimesh

    binary = DATA / "lmo_obj_000011_glue_decimated.ply"
    mesh = trimesh.load(binary, process=False)
    ascii_path = tmp_path / "glue_ascii.ply"
    mesh.export(ascii_path, encoding="ascii")
    ref = bop_toolkit.call("""
from bop_toolkit_lib import inout
out["b"] = inout.load_ply(inp["b"])["pts"]
out["a"] = inout.load_ply(inp["a"])["pts"]
""", b=str(binary), a=str(ascii_path))
    np.testing.assert_array_equal(read_ply_vertices(binary), ref["b"])
    np.testing.assert_array_equal(read_ply_vertices(ascii_path), ref["a"])
