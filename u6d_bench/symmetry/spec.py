"""SymmetrySpec: one type for an object's pose ambiguity (the paper's four cases).

1. none (C1);
2. a finite group of rigid transforms;
3. one continuous rotation axis (direction + a point on it), optionally with discrete
   elements that preserve the axis line (a cylinder's 180 degree flip);
4. a sphere: every rotation about a centre.

A symmetry ``S = [R_S | t_S]`` acts in the model frame (metres): the ground truth
``P_g`` is equivalent to ``P_g ∘ S``, i.e. ``R = R_g R_S``, ``t = R_g t_S + t_g`` (BOP).
The case is derived from the content; it is never stored separately.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import compose, rotation_about_line, rotation_angle
from u6d_bench.symmetry.group import (  # noqa: F401  (the tolerances: old import path too)
    MAX_GROUP,
    REPAIR_TOL,
    ROUNDING_TOL,
    SAME_ROT_RAD,
    SAME_T_M,
    as_transforms,
    checked_rotations,
    close_group,
    dedupe,
    element_orders,
    with_identity_first,
)


class SymmetryCase(enum.IntEnum):
    """The paper's four cases of an object's symmetry set.

    An ``IntEnum``, so that a case still equals its number (``SymmetryCase.AXIS == 3``), orders
    like it (``case <= SymmetryCase.FINITE``: a finite set) and ``json.dumps`` writes it as the
    plain int; YAML writers must pass ``int(case)`` (``yaml.safe_dump`` refuses enums).

    Examples
    --------
    >>> from u6d_bench.symmetry import SymmetryCase, SymmetrySpec
    >>> SymmetrySpec.continuous([0, 0, 1]).case
    <SymmetryCase.AXIS: 3>
    >>> SymmetryCase.AXIS == 3, SymmetryCase(4).name, f"case {SymmetryCase.FINITE}"
    (True, 'SPHERE', 'case 2')
    """

    #: No symmetry (C1): one pose is correct.
    NONE = 1
    #: A finite group of rigid transforms (Cn, Dn, T, O, I, ...).
    FINITE = 2
    #: One continuous rotation axis, optionally with a 180 degree flip (C-inf, D-inf).
    AXIS = 3
    #: Every rotation about a centre (SO(3)).
    SPHERE = 4


@dataclass(frozen=True, eq=False)
class SymmetrySpec:
    """An object's pose ambiguity, in the model frame, metres.

    Parameters
    ----------
    R : (K, 3, 3) float
        Rotations of the discrete elements, identity first.
    t : (K, 3) float
        Translations of the discrete elements, metres.
    axis : (3,) float or None
        Unit direction of the continuous symmetry axis (case 3).
    axis_point : (3,) float or None
        A point on that axis, metres (the point closest to the model origin).
    sphere_center : (3,) float or None
        Centre of a spherical symmetry (case 4), metres.

    Notes
    -----
    Use the constructors :meth:`none`, :meth:`finite`, :meth:`continuous`, :meth:`sphere`
    and the readers :meth:`from_bop`, :meth:`from_yaml`, :meth:`from_authors`: they
    validate; the raw constructor does not.
    """

    R: np.ndarray = field(default_factory=lambda: np.eye(3)[None])
    t: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    axis: np.ndarray | None = None
    axis_point: np.ndarray | None = None
    sphere_center: np.ndarray | None = None

    # ------------------------------------------------------------------ constructors
    @classmethod
    def none(cls) -> SymmetrySpec:
        """No symmetry (case 1).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> s = SymmetrySpec.none()
        >>> s.case, s.group_name, s.order
        (<SymmetryCase.NONE: 1>, 'C1', 1)
        """
        return cls()

    @classmethod
    def finite(
        cls,
        transforms,
        *,
        obj: str | int | None = None,
        complete: bool = True,
        generators: bool = False,
    ) -> SymmetrySpec:
        """A finite group from 4x4 transforms in metres (identity optional).

        Rotations are checked (det +1, orthonormal); ones off by rounding are
        re-orthonormalised with a :class:`~u6d_bench.errors.U6DWarning`. The set is checked
        for closure under composition; missing products are added with a warning naming
        them (``complete=False`` raises instead; ``generators=True`` completes silently,
        for a set given as generators on purpose).

        Examples
        --------
        >>> import numpy as np
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # half turn about z, as a 4x4 transform
        >>> s = SymmetrySpec.finite([flip])
        >>> s.case, s.group_name, s.order, s.transforms.shape
        (<SymmetryCase.FINITE: 2>, 'C2', 2, (2, 4, 4))
        """
        T = as_transforms(transforms, obj)
        R, t = checked_rotations(T[:, :3, :3], obj), T[:, :3, 3].copy()
        R, t = with_identity_first(R, t)
        R, t = dedupe(R, t)
        R, t = close_group(R, t, obj=obj, complete=complete, warn=not generators)
        return cls(R=R, t=t)

    @classmethod
    def continuous(
        cls,
        axis,
        point=(0.0, 0.0, 0.0),
        discrete=None,
        *,
        obj: str | int | None = None,
    ) -> SymmetrySpec:
        """A continuous axis through ``point`` (metres), with optional discrete flips.

        Each discrete element must map the axis line onto itself (a rotation about the
        axis, which is redundant and dropped, or a 180 degree flip about a perpendicular
        line through the axis).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> can = SymmetrySpec.continuous([0, 0, -2])  # normalised, sign made canonical
        >>> can.case, can.group_name, can.axis.tolist() == [0, 0, 1]
        (<SymmetryCase.AXIS: 3>, 'C-inf', True)
        >>> box_can = SymmetrySpec.continuous([0, 0, 1], discrete=[[[1, 0, 0, 0], [0, -1, 0, 0],
        ...                                                          [0, 0, -1, 0], [0, 0, 0, 1]]])
        >>> box_can.group_name, box_can.has_flip
        ('D-inf', True)
        """
        a = np.asarray(axis, dtype=np.float64).reshape(-1)
        p = np.asarray(point, dtype=np.float64).reshape(-1)
        if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
            raise U6DError(
                f"continuous symmetry axis must be a non-zero 3-vector, got {a.tolist()}",
                obj=obj,
                hint="give the axis direction as three numbers, e.g. [0, 0, 1].",
            )
        if p.shape != (3,) or not np.isfinite(p).all():
            raise U6DError(f"axis point must be a finite 3-vector, got {p.tolist()}", obj=obj)
        a = a / np.linalg.norm(a)
        # Canonical sign and point: largest component positive, point closest to origin.
        if a[np.argmax(np.abs(a))] < 0:
            a = -a
        p = p - a * (p @ a)
        Rs, ts = [np.eye(3)], [np.zeros(3)]
        if discrete is not None and len(np.asarray(discrete)) > 0:
            T = as_transforms(discrete, obj)
            R, t = checked_rotations(T[:, :3, :3], obj), T[:, :3, 3]
            for Ri, ti in zip(R, t):
                ra = Ri @ a
                moved = Ri @ p + ti
                off_line = np.linalg.norm((moved - p) - a * ((moved - p) @ a))
                if off_line > SAME_T_M or abs(abs(ra @ a) - 1.0) > 1e-3:
                    raise U6DError(
                        "a discrete element combined with a continuous axis must map the "
                        "axis line onto itself",
                        obj=obj,
                        hint="keep only flips about lines that cross the axis at right angles.",
                    )
                if ra @ a < 0 and len(Rs) == 1:
                    Rs.append(Ri)
                    ts.append(ti)
                # Rotations about the axis itself, and further flips, are implied.
        return cls(R=np.array(Rs), t=np.array(ts), axis=a, axis_point=p)

    @classmethod
    def sphere(cls, center=(0.0, 0.0, 0.0), *, obj: str | int | None = None) -> SymmetrySpec:
        """Every rotation about ``center`` (metres): case 4.

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> ball = SymmetrySpec.sphere([0.0, 0.0, 0.03])
        >>> ball.case, ball.group_name
        (<SymmetryCase.SPHERE: 4>, 'SO(3)')
        """
        c = np.asarray(center, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise U6DError(f"sphere centre must be a finite 3-vector, got {c.tolist()}", obj=obj)
        return cls(sphere_center=c)

    # ------------------------------------------------------------------ derived
    @property
    def case(self) -> SymmetryCase:
        """1 none, 2 finite group, 3 continuous axis, 4 sphere (a :class:`SymmetryCase`)."""
        if self.sphere_center is not None:
            return SymmetryCase.SPHERE
        if self.axis is not None:
            return SymmetryCase.AXIS
        return SymmetryCase.FINITE if len(self.R) > 1 else SymmetryCase.NONE

    @property
    def has_flip(self) -> bool:
        """Case 3 only: whether a 180 degree flip of the axis belongs to the set."""
        return self.axis is not None and len(self.R) > 1

    @property
    def order(self) -> int | float:
        """Number of elements: finite for cases 1-2, ``inf`` otherwise."""
        return len(self.R) if self.case <= SymmetryCase.FINITE else math.inf

    @cached_property
    def group_name(self) -> str:
        """Schoenflies-style name: C1, Cn, Dn, T, O, I, C-inf, D-inf, SO(3)."""
        case = self.case
        if case == SymmetryCase.SPHERE:
            return "SO(3)"
        if case == SymmetryCase.AXIS:
            return "D-inf" if self.has_flip else "C-inf"
        n = len(self.R)
        if n == 1:
            return "C1"
        orders = element_orders(self.R)
        top = int(orders.max())
        if top == n:
            return f"C{n}"
        if n == 2 * top and (orders == 2).sum() >= top:
            return f"D{top}"
        if n == 12 and top == 3:
            return "T"
        if n == 24 and top == 4:
            return "O"
        if n == 60 and top == 5:
            return "I"
        return f"G{n}"

    @property
    def transforms(self) -> np.ndarray:
        """The discrete elements as (K, 4, 4) homogeneous matrices, metres."""
        T = np.zeros((len(self.R), 4, 4))
        T[:, :3, :3] = self.R
        T[:, :3, 3] = self.t
        T[:, 3, 3] = 1.0
        return T

    def elements(
        self,
        continuous_steps: int | None = None,
        *,
        max_sym_disc_step: float = 0.01,
        bop_compat: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """A finite set of symmetry transforms.

        Parameters
        ----------
        continuous_steps : int, optional
            Angles per continuous axis. Default: BOP's ``ceil(pi / max_sym_disc_step)``
            (315 for the default step 0.01).
        max_sym_disc_step : float
            BOP's step parameter (radians-like; BOP scales it by the diameter away).
        bop_compat : bool
            Reproduce BOP's ``get_symmetry_transformations`` (toolkit commit cea62d6):
            angles ``i * 2 pi / n`` for ``i = 0..n-1`` (the identity included, as the
            toolkit samples since 2023), several continuous axes concatenated, not
            composed, duplicates kept. (The BOP modes sample the raw ``models_info.json``
            entry instead: :func:`~u6d_bench.symmetry.formats.bop_symmetry_transformations`,
            which also keeps discrete elements that this spec folds into its axis.)

        Returns
        -------
        R : (M, 3, 3) float
        t : (M, 3) float, metres
            Every discrete element composed with every sampled rotation (continuous ∘
            discrete, BOP's order). A sphere is sampled as BOP would read our
            :meth:`to_bop` entry: three orthogonal axes through the centre, concatenated
            (this does not cover SO(3)).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> R, t = SymmetrySpec.continuous([0, 0, 1]).elements(30)  # the authors' sampling
        >>> R.shape, t.shape
        ((30, 3, 3), (30, 3))
        """
        axes = self._continuous_axes()
        if not axes:
            return self.R.copy(), self.t.copy()
        n = int(continuous_steps) if continuous_steps else int(np.ceil(np.pi / max_sym_disc_step))
        if n < 1:
            raise U6DError(f"continuous_steps must be >= 1, got {n}")
        angles = 2.0 * np.pi * np.arange(n) / n
        lines = [rotation_about_line(a, p, angles) for a, p in axes]
        Rc = np.concatenate([R for R, _ in lines])
        tc = np.concatenate([t for _, t in lines])
        if not bop_compat and len(axes) > 1:
            Rc, tc = dedupe(Rc, tc)
        R, t = compose(Rc[None], tc[None], self.R[:, None], self.t[:, None])
        return R.reshape(-1, 3, 3), t.reshape(-1, 3)

    def _continuous_axes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        if self.axis is not None:
            assert self.axis_point is not None  # an axis always comes with its point
            return [(self.axis, self.axis_point)]
        if self.sphere_center is not None:
            return [(e, self.sphere_center) for e in np.eye(3)]
        return []

    def discrete_mod_axis(self) -> tuple[np.ndarray, np.ndarray]:
        """Case 3: representatives of the discrete part modulo rotations about the axis."""
        return self.R.copy(), self.t.copy()

    def is_close(self, other: SymmetrySpec, tol_m: float = 1e-6, tol_rad: float = 1e-6) -> bool:
        """Same ambiguity set within tolerances (order of elements ignored).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> SymmetrySpec.continuous([0, 0, 1]).is_close(SymmetrySpec.continuous([0, 0, -1]))
        True
        >>> SymmetrySpec.continuous([0, 0, 1]).is_close(SymmetrySpec.none())
        False
        """
        if self.case != other.case:
            return False
        if self.case == SymmetryCase.SPHERE:
            assert self.sphere_center is not None and other.sphere_center is not None
            return bool(np.linalg.norm(self.sphere_center - other.sphere_center) <= tol_m)
        if self.case == SymmetryCase.AXIS:
            a, b = self.axis, other.axis
            assert a is not None and b is not None
            assert self.axis_point is not None and other.axis_point is not None
            if abs(abs(a @ b) - 1) > tol_rad**2 + 1e-12 and np.linalg.norm(
                np.cross(a, b)
            ) > tol_rad:
                return False
            if np.linalg.norm(self.axis_point - other.axis_point) > tol_m:
                return False
            return self.has_flip == other.has_flip
        if len(self.R) != len(other.R):
            return False
        rel = np.einsum("aji,bjk->abik", self.R, other.R)
        same = (rotation_angle(rel) <= tol_rad) & (
            np.linalg.norm(self.t[:, None] - other.t[None], axis=-1) <= tol_m
        )
        return bool(same.any(axis=1).all() and same.any(axis=0).all())

    def __repr__(self) -> str:
        if self.case == SymmetryCase.SPHERE:
            assert self.sphere_center is not None  # what makes it case 4
            return f"SymmetrySpec(SO(3), center={np.round(self.sphere_center, 6).tolist()})"
        if self.case == SymmetryCase.AXIS:
            assert self.axis is not None and self.axis_point is not None
            return (
                f"SymmetrySpec({self.group_name}, axis={np.round(self.axis, 6).tolist()}, "
                f"point={np.round(self.axis_point, 6).tolist()})"
            )
        return f"SymmetrySpec({self.group_name}, |G|={len(self.R)})"

    # ------------------------------------------------------------------ formats
    @classmethod
    def from_bop(cls, entry: dict, *, obj: str | int | None = None) -> SymmetrySpec:
        """Read the symmetry fields of a BOP ``models_info.json`` entry (mm).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> entry = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
        >>> SymmetrySpec.from_bop(entry).group_name
        'C-inf'
        """
        from u6d_bench.symmetry.formats import spec_from_bop

        return spec_from_bop(entry, obj=obj)

    def to_bop(self) -> dict:
        """The symmetry fields of a BOP ``models_info.json`` entry (mm).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> SymmetrySpec.continuous([0, 0, 1], point=[0.0, 0.01, 0.0]).to_bop()  # mm
        {'symmetries_continuous': [{'axis': [0.0, 0.0, 1.0], 'offset': [0.0, 10.0, 0.0]}]}
        """
        from u6d_bench.symmetry.formats import spec_to_bop

        return spec_to_bop(self)

    @classmethod
    def from_yaml(cls, source, *, obj: str | int | None = None) -> SymmetrySpec:
        """Read our YAML format from a path or a YAML string (see ``symmetry_specs/``).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> text = SymmetrySpec.continuous([0, 0, 1]).to_yaml()
        >>> SymmetrySpec.from_yaml(text).group_name
        'C-inf'
        """
        from u6d_bench.symmetry.formats import spec_from_yaml

        return spec_from_yaml(source, obj=obj)

    def to_yaml(self, path=None, **meta) -> str:
        """Write our YAML format; returns the text and writes it to ``path`` if given.

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> print(SymmetrySpec.sphere().to_yaml().strip())
        # u6d-bench symmetry spec: symmetries act in the model frame, x -> R x + t.
        # 'case' and 'group' are derived from the elements and checked on reading.
        format: u6d-symmetry/1
        units: m
        case: 4
        group: SO(3)
        discrete: []
        continuous: null
        sphere:
          center_m: [0.0, 0.0, 0.0]
        """
        from u6d_bench.symmetry.formats import spec_to_yaml

        return spec_to_yaml(self, path=path, **meta)

    @classmethod
    def from_authors(cls, d: dict, *, obj: str | int | None = None) -> SymmetrySpec:
        """Read the authors' per-axis dict (x/y/z -> order n or "inf", axes through 0).

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> SymmetrySpec.from_authors({"x": 1, "y": 1, "z": "inf"}).group_name
        'C-inf'
        >>> SymmetrySpec.from_authors({"x": 2, "y": 2, "z": 2}).order
        4
        """
        from u6d_bench.symmetry.formats import spec_from_authors

        return spec_from_authors(d, obj=obj)

    def to_authors(self) -> dict:
        """The authors' per-axis dict; raises if the axes are not the model axes.

        Examples
        --------
        >>> from u6d_bench.symmetry import SymmetrySpec
        >>> SymmetrySpec.continuous([0, 0, 1]).to_authors()
        {'x': 1, 'y': 1, 'z': 'inf'}
        """
        from u6d_bench.symmetry.formats import spec_to_authors

        return spec_to_authors(self)
