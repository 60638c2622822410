"""Which length unit a number was most likely written in (mm read as m, cm read as mm, ...).

One helper for every place where a length arrives with an assumed unit and can be checked
against what is plausible: translations of a result file against the split's camera
distances (:mod:`u6d_bench.results.units`), a mesh's size against the size of objects
(the annotator and the bundle builder).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

#: Metres per unit.
METRES_PER = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "um": 1e-6, "in": 0.0254}
#: Words for messages.
UNIT_WORDS = {"m": "metres", "dm": "decimetres", "cm": "centimetres", "mm": "millimetres",
              "um": "micrometres", "in": "inches"}
#: Plausible size of a graspable / tabletop object: diameter in metres. A 3 mm screw and a
#: 1.5 m chair are both possible; a 3.6 m "part" is most likely a 3.6 mm one.
OBJECT_DIAMETER_M = (0.003, 1.5)


@dataclass(frozen=True)
class UnitGuess:
    """A likely unit of a value that was read in another one.

    Attributes
    ----------
    unit : str
        The unit the value was most likely written in (a key of :data:`METRES_PER`).
    assumed : str
        The unit it was read in.
    factor : float
        Multiply the value by this to convert it to ``assumed`` (cm read as mm: 10).
    value_m : float
        The value in metres if it is in ``unit``.
    """

    unit: str
    assumed: str
    factor: float
    value_m: float

    def describe(self) -> str:
        """E.g. ``"centimetres (x10 to millimetres)"``."""
        f = self.factor
        fs = f"{f:g}" if f >= 1 else f"1/{1 / f:g}"
        return f"{UNIT_WORDS[self.unit]} (x{fs} to {UNIT_WORDS[self.assumed]})"


def likely_unit(
    value: float,
    assumed: str,
    plausible_m: tuple[float, float],
    candidates: Sequence[str] = ("mm", "cm", "m", "dm", "um"),
) -> UnitGuess | None:
    """The unit ``value`` was likely written in, if read in ``assumed`` it is implausible.

    Parameters
    ----------
    value : float
        A positive length as read, in ``assumed`` units.
    assumed : str
        The unit it was read in ("mm", "m", ...).
    plausible_m : (low, high)
        The plausible range of the quantity, metres.
    candidates : sequence of str
        Units to try, in order of preference (the first one that puts the value inside
        ``plausible_m`` wins; e.g. mm before cm for a mesh file).

    Returns
    -------
    UnitGuess or None
        None when the value is plausible as read, or when no candidate makes it plausible
        (then the caller has no better guess than the assumed unit).
    """
    lo, hi = plausible_m
    if not (math.isfinite(value) and value > 0):
        return None
    as_read = value * METRES_PER[assumed]
    if lo <= as_read <= hi:
        return None
    for unit in candidates:
        if unit == assumed:
            continue
        v_m = value * METRES_PER[unit]
        if lo <= v_m <= hi:
            return UnitGuess(unit=unit, assumed=assumed,
                             factor=METRES_PER[unit] / METRES_PER[assumed], value_m=v_m)
    return None


def mesh_unit_warning(diameter_m: float, unit: str, *, given: bool = False,
                      fix: str | None = None) -> str | None:
    """A warning when a mesh read in ``unit`` has an implausible object size, else None.

    Parameters
    ----------
    diameter_m : float
        The model's diameter (or bounding-box diagonal) in metres as read.
    unit : str
        The unit the file was read in.
    given : bool
        Whether the user stated the unit (then the hint says to check it, not to pass it).
    fix : str, optional
        The advice to end with (default: about the annotator's ``--units``).
    """
    value = diameter_m / METRES_PER[unit]
    guess = likely_unit(value, unit, OBJECT_DIAMETER_M, candidates=("mm", "cm", "m"))
    if guess is None:
        return None
    how = fix or (("check --units" if given else f"pass --units {guess.unit}") + " if so")
    return (f"the model is {diameter_m:.4g} m across read in {UNIT_WORDS[unit]}, implausible "
            f"for an object ({OBJECT_DIAMETER_M[0] * 1000:g} mm to {OBJECT_DIAMETER_M[1]:g} m): "
            f"the file is likely in {guess.describe()}, a {_length(guess.value_m)} object; "
            f"{how}")


def _length(v_m: float) -> str:
    return f"{v_m * 1000:.3g} mm" if v_m < 1 else f"{v_m:.3g} m"
