"""The metric names the evaluator and reports use, with units and symmetry handling."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MetricInfo:
    """What one metric measures.

    Attributes
    ----------
    name : str
        Registry key and column name in the errors table.
    unit : str
        "m", "deg" or "px".
    needs_K : bool
        Whether the camera matrix is required.
    needs_spec : bool
        Whether the function takes a SymmetrySpec.
    cases : tuple of int
        Symmetry cases (1 none, 2 finite, 3 axis, 4 sphere) the metric honours exactly;
        for other cases it ignores the symmetry, samples it, or refuses (see ``note``).
    lower_is_better : bool
    function : str
        ``module:attr`` of the implementation.
    note : str
    """

    name: str
    unit: str
    needs_K: bool
    needs_spec: bool
    cases: tuple[int, ...]
    function: str
    note: str
    lower_is_better: bool = True


_M = "u6d_bench.metrics"

METRICS: dict[str, MetricInfo] = {
    m.name: m
    for m in (
        MetricInfo("add", "m", False, False, (1,), f"{_M}.distances:add",
                   "ADD; symmetry ignored."),
        MetricInfo("add_s", "m", False, False, (1, 2, 3, 4), f"{_M}.distances:add_s",
                   "ADD-S (GT point -> nearest estimated point); symmetry-agnostic, "
                   "lower bound of IADD."),
        MetricInfo("acpd", "m", False, True, (1, 2), f"{_M}.distances:acpd",
                   "Finite groups; continuous sets only sampled (continuous_steps)."),
        MetricInfo("mcpd", "m", False, True, (1, 2), f"{_M}.distances:mcpd",
                   "Finite groups; continuous sets only sampled (continuous_steps)."),
        MetricInfo("iadd", "m", False, True, (1, 2, 3, 4), f"{_M}.iadd:iadd",
                   "Exact infimum of ADD over the symmetry set (the paper's metric)."),
        MetricInfo("iadd_sampled30", "m", False, True, (1, 2), f"{_M}.iadd:iadd",
                   "The authors' sampled IADD (continuous_steps=30): an upper bound."),
        MetricInfo("mssd", "m", False, True, (1, 2), f"{_M}.maximum:mssd",
                   "BOP mode: continuous symmetries sampled at 315 angles (overestimates)."),
        MetricInfo("mssd_exact", "m", False, True, (1, 2, 3, 4), f"{_M}.maximum:mssd",
                   "mode='exact': continuous minimum."),
        MetricInfo("mspd", "px", True, True, (1, 2), f"{_M}.maximum:mspd",
                   "BOP mode: continuous symmetries sampled at 315 angles."),
        MetricInfo("mspd_exact", "px", True, True, (1, 2, 3), f"{_M}.maximum:mspd",
                   "mode='exact': axis minimum by a 1 degree scan + golden-section "
                   "refinement; spheres refused."),
        MetricInfo("re", "deg", False, True, (1, 2, 3, 4), f"{_M}.rotation_translation:re",
                   "BOP rotation error, min over the symmetry set (closed form for axes)."),
        MetricInfo("te", "m", False, True, (1, 2, 3, 4), f"{_M}.rotation_translation:te",
                   "BOP translation error, min over the symmetry set (depends on the "
                   "model origin)."),
    )
}

#: Extra keyword arguments that make a registry entry from its function.
OPTIONS: dict[str, dict] = {
    "iadd_sampled30": {"continuous_steps": 30},
    "mssd": {"mode": "bop"},
    "mssd_exact": {"mode": "exact"},
    "mspd": {"mode": "bop"},
    "mspd_exact": {"mode": "exact"},
}


def get_metric(name: str):
    """(MetricInfo, callable with the registry's options bound) for a metric name.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.metrics import get_metric
    >>> info, fn = get_metric("add_s")
    >>> info.unit
    'm'
    >>> fn(np.eye(3)[None], np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 3)), np.ones((4, 3)))
    array([0.])
    """
    import functools
    import importlib

    from u6d_bench.errors import U6DError

    if name not in METRICS:
        raise U6DError(
            f"unknown metric {name!r}",
            hint=f"choose from {', '.join(sorted(METRICS))}.",
        )
    info = METRICS[name]
    mod, attr = info.function.split(":")
    fn = getattr(importlib.import_module(mod), attr)
    opts = OPTIONS.get(name)
    return info, (functools.partial(fn, **opts) if opts else fn)
