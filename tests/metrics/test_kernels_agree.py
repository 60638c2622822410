"""The compiled (numba) and numpy kernels give the same value for every metric and case.

The reference tests run whichever kernels are installed; this file pins both against each
other, so the numpy fallback stays exact where numba is installed and vice versa.
"""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.geometry import jit
from u6d_bench.metrics.registry import METRICS, get_metric
from u6d_bench.symmetry.spec import SymmetrySpec

from .conftest import EGGBOX_BOP, GLUE_BOP, can_specs, random_pairs

pytest.importorskip("numba")

#: Metrics with the (R_e, t_e, R_g, t_g, points[, spec]) signature.
_POINT_MODULES = ("distances", "iadd", "maximum")
POINT_METRICS = [m for m, info in METRICS.items()
                 if not info.needs_K and info.function.split(":")[0].endswith(_POINT_MODULES)]


def _specs(glue, eggbox, can):
    axis, axis_flip = can_specs(can)
    return {
        "none": (glue, SymmetrySpec.none()),
        "glue C2 (BOP)": (glue, SymmetrySpec.from_bop({"symmetries_discrete": [GLUE_BOP]})),
        "eggbox C2 (BOP)": (eggbox, SymmetrySpec.from_bop({"symmetries_discrete": [EGGBOX_BOP]})),
        "can C-inf": (can, axis),
        "can D-inf": (can, axis_flip),
        "sphere": (can - can.mean(axis=0), SymmetrySpec.sphere([0.0, 0.0, 0.0])),
    }


@pytest.mark.parametrize("metric", POINT_METRICS)
def test_numba_equals_numpy(metric, glue, eggbox, can, monkeypatch):
    info, fn = get_metric(metric)
    poses = random_pairs(150, 11)
    for name, (pts, spec) in _specs(glue, eggbox, can).items():
        if spec.case not in info.cases:
            continue
        args = (*poses, pts) + ((spec,) if info.needs_spec else ())
        monkeypatch.setenv(jit.ENV_VAR, "numba")
        compiled = fn(*args)
        monkeypatch.setenv(jit.ENV_VAR, "numpy")
        plain = fn(*args)
        np.testing.assert_allclose(compiled, plain, rtol=1e-10, atol=1e-12,
                                   err_msg=f"{metric} on {name}")
