"""MSSD/MSPD in BOP mode equal a transcription of the BOP toolkit's own formula."""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.metrics import mspd, mssd
from u6d_bench.symmetry.spec import SymmetrySpec

from .conftest import EGGBOX_BOP, GLUE_BOP, random_pairs
from .reference import bop_get_symmetry_transformations, bop_mspd, bop_mssd

K_LMO = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])


def _both(info, pts_m, seed, n=6):
    """Ours (metres / px) and BOP's (mm / px) on the same poses."""
    spec = SymmetrySpec.from_bop(info, obj="test")
    R_e, t_e, R_g, t_g = random_pairs(n, seed)
    ours = mssd(R_e, t_e, R_g, t_g, pts_m, spec, mode="bop")
    ours_p = mspd(R_e, t_e, R_g, t_g, pts_m, spec, K_LMO, mode="bop")
    syms = bop_get_symmetry_transformations(info, max_sym_disc_step=0.01)
    pts_mm = pts_m * 1000.0
    bop = [bop_mssd(R_e[b], t_e[b] * 1000, R_g[b], t_g[b] * 1000, pts_mm, syms) for b in range(n)]
    bop_p = [
        bop_mspd(R_e[b], t_e[b] * 1000, R_g[b], t_g[b] * 1000, K_LMO, pts_mm, syms)
        for b in range(n)
    ]
    return ours * 1000.0, np.array(bop), ours_p, np.array(bop_p), len(syms)


@pytest.mark.parametrize(
    "name,entry", [("lmo_obj_000010_eggbox", EGGBOX_BOP), ("lmo_obj_000011_glue", GLUE_BOP)]
)
def test_lmo_discrete_symmetries(name, entry, request):
    pts = request.getfixturevalue(name.split("_")[-1])
    ours, bop, ours_p, bop_p, n_syms = _both({"symmetries_discrete": [entry]}, pts, 20)
    assert n_syms == 2
    # SymmetrySpec re-orthonormalises BOP's 6-decimal rotations (a ~1e-6 change), which
    # moves a 150 mm object's points by well under a micrometre.
    np.testing.assert_allclose(ours, bop, rtol=0, atol=1e-3)
    np.testing.assert_allclose(ours_p, bop_p, rtol=0, atol=1e-2)


def test_continuous_axis_with_offset(can):
    info = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [-9.3, 84.2, 0.0]}]}
    ours, bop, ours_p, bop_p, n_syms = _both(info, can[::4], 21, n=3)
    assert n_syms == 315  # ceil(pi / 0.01): the current toolkit keeps the angle 0
    np.testing.assert_allclose(ours, bop, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ours_p, bop_p, rtol=1e-9, atol=1e-7)
