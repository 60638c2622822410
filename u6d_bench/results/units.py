"""Is t in millimetres? The file's camera distances against the split's and its objects' sizes.

BOP's result format wants t in mm. Metres (every |t| below 5) are a whole-file error in
:mod:`u6d_bench.results.validate`; this module catches the other power-of-ten slips
(centimetres, decimetres, micrometres) that would otherwise score 0 everywhere without a
word: the median camera distance ``|t|`` of the estimates is compared with the range of
the split's ground-truth distances (widened by :data:`DEPTH_SLACK` each way, since
estimates may be wrong) and with the size of its objects (a camera closer than the
objects' median diameter would sit inside them).
"""

from __future__ import annotations

import numpy as np

from u6d_bench.geometry.units import UNIT_WORDS, likely_unit

#: The plausible range of estimated distances: the GT range divided / multiplied by this.
DEPTH_SLACK = 3.0
#: Problem kind of the finding (``u6d-eval`` refuses such a file unless --units-ok).
KIND = "t_units"


def check_t_units(t_mm: np.ndarray, bundle) -> tuple[str, str, float] | None:
    """A message and fix when the translations look like another unit than mm.

    Parameters
    ----------
    t_mm : (n, 3) float
        The file's translations as read (mm), valid rows only.
    bundle : Bundle
        The split (GT distances in ``bundle.gt.t_m``, object diameters).

    Returns
    -------
    (message, fix, median_mm) or None
        None when the distances are plausible in mm or nothing better fits.
    """
    if bundle is None or len(bundle.gt) == 0 or len(t_mm) == 0:
        return None
    dist_mm = np.linalg.norm(np.asarray(t_mm, dtype=np.float64), axis=1)
    med = float(np.median(dist_mm))
    gt_d = np.linalg.norm(bundle.gt.t_m, axis=1)
    lo, hi = float(gt_d.min()), float(gt_d.max())
    diam = np.array([o.diameter_m for o in bundle.objects.values()], dtype=np.float64)
    diam = diam[np.isfinite(diam) & (diam > 0)]
    size = float(np.median(diam)) if len(diam) else 0.0
    plausible = (max(lo / DEPTH_SLACK, size), hi * DEPTH_SLACK)
    guess = likely_unit(med, "mm", plausible, candidates=("cm", "dm", "m", "um"))
    if guess is None:
        return None
    sizes = (f" and its objects are {diam.min() * 1000:.0f}-{diam.max() * 1000:.0f} mm across"
             if len(diam) else "")
    message = (
        f"t looks like {UNIT_WORDS[guess.unit]}, not millimetres: the median camera distance "
        f"|t| is {med:.4g}, i.e. {med / 1000:.3g} m in mm, but the split's GT distances are "
        f"{lo:.3g}-{hi:.3g} m{sizes}; read in {guess.unit} it is {guess.value_m:.3g} m. "
        "Scored as it is, every estimate would fail")
    fs = f"{guess.factor:g}" if guess.factor >= 1 else f"1/{1 / guess.factor:g}"
    fix = (f"multiply t by {fs} ({guess.unit} -> mm; BOP's result format wants mm); if the "
           "units are right, pass --units-ok to u6d-eval")
    return message, fix, med
