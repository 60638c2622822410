"""SymmetrySpec <-> file formats: BOP ``models_info.json``, our YAML, the authors' dict.

BOP stores translations and axis offsets in millimetres; the spec uses metres. A sphere
has no BOP form: we write three orthogonal continuous axes (so BOP tools still read
something sensible) plus the extension field ``u6d_sphere_center`` (mm) that we read back.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import rotation_about_axis, to_matrix
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

YAML_FORMAT = "u6d-symmetry/1"
BOP_SPHERE_KEY = "u6d_sphere_center"
_UNITS = {"m": 1.0, "mm": 1e-3}


# ---------------------------------------------------------------------- BOP
def _vec3(value, field_name: str, obj) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        v = np.array([])
    if v.shape != (3,) or not np.isfinite(v).all():
        raise U6DError(
            f"field '{field_name}' must be three finite numbers, got {value!r}", obj=obj
        )
    return v


def spec_from_bop(entry: dict, *, obj=None) -> SymmetrySpec:
    """Read ``symmetries_discrete`` / ``symmetries_continuous`` (mm) of one BOP entry."""
    if not isinstance(entry, dict):
        raise U6DError(f"models_info entry must be an object, got {type(entry).__name__}", obj=obj)
    if BOP_SPHERE_KEY in entry:
        center_mm = _vec3(entry[BOP_SPHERE_KEY], BOP_SPHERE_KEY, obj)
        return SymmetrySpec.sphere(center_mm / 1000.0, obj=obj)
    disc = entry.get("symmetries_discrete") or []
    T = []
    for i, row in enumerate(disc):
        try:
            m = np.asarray(row, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            m = np.array([])
        if m.shape != (16,) or not np.isfinite(m).all():
            raise U6DError(
                f"symmetries_discrete[{i}] must be 16 finite numbers (row-major 4x4), got {row!r}",
                obj=obj,
            )
        M = m.reshape(4, 4).copy()
        M[:3, 3] /= 1000.0
        T.append(M)
    cont = entry.get("symmetries_continuous") or []
    axes = []
    for i, c in enumerate(cont):
        if not isinstance(c, dict) or "axis" not in c:
            raise U6DError(f"symmetries_continuous[{i}] must have an 'axis'", obj=obj)
        a = _vec3(c["axis"], f"symmetries_continuous[{i}].axis", obj)
        if np.linalg.norm(a) < 1e-9:
            raise U6DError(f"symmetries_continuous[{i}].axis is zero", obj=obj)
        p = _vec3(c.get("offset", [0, 0, 0]), f"symmetries_continuous[{i}].offset", obj) / 1000.0
        axes.append((a / np.linalg.norm(a), p))
    if len(axes) >= 2:
        return _sphere_from_axes(axes, obj)
    if len(axes) == 1:
        return SymmetrySpec.continuous(axes[0][0], axes[0][1], discrete=T or None, obj=obj)
    if T:
        return SymmetrySpec.finite(T, obj=obj)
    return SymmetrySpec.none()


def _sphere_from_axes(axes, obj) -> SymmetrySpec:
    """Two non-parallel continuous axes generate SO(3) about their common point."""
    A = np.array([a for a, _ in axes])
    if np.linalg.matrix_rank(A, tol=1e-6) < 2:
        raise U6DError(
            "several parallel continuous axes: an object has at most one continuous axis",
            obj=obj,
            hint="keep one symmetries_continuous entry.",
        )
    # Least-squares point closest to every axis line.
    M = np.zeros((3, 3))
    b = np.zeros(3)
    for a, p in axes:
        P = np.eye(3) - np.outer(a, a)
        M += P
        b += P @ p
    c = np.linalg.solve(M, b)
    for a, p in axes:
        d = (c - p) - a * ((c - p) @ a)
        if np.linalg.norm(d) > 1e-3:
            raise U6DError(
                "continuous axes do not meet in one point, so they describe no rigid "
                "symmetry group",
                obj=obj,
            )
    return SymmetrySpec.sphere(c, obj=obj)


def _round(x) -> list[float]:
    return [float(round(v, 9)) + 0.0 for v in np.asarray(x, dtype=np.float64).reshape(-1)]


def spec_to_bop(spec: SymmetrySpec) -> dict:
    """The symmetry fields of a ``models_info.json`` entry, mm (identity omitted)."""
    out: dict = {}
    if spec.case == SymmetryCase.SPHERE:
        assert spec.sphere_center is not None  # what makes it case 4
        c_mm = spec.sphere_center * 1000.0
        out["symmetries_continuous"] = [
            {"axis": _round(e), "offset": _round(c_mm)} for e in np.eye(3)
        ]
        out[BOP_SPHERE_KEY] = _round(c_mm)
        return out
    T = spec.transforms[1:].copy()
    T[:, :3, 3] *= 1000.0
    if len(T):
        out["symmetries_discrete"] = [_round(m) for m in T]
    if spec.case == SymmetryCase.AXIS:
        assert spec.axis is not None and spec.axis_point is not None  # case 3
        out["symmetries_continuous"] = [
            {"axis": _round(spec.axis), "offset": _round(spec.axis_point * 1000.0)}
        ]
    return out


# ---------------------------------------------------------------------- YAML
def spec_to_yaml(spec: SymmetrySpec, path=None, **meta) -> str:
    """Our human-readable format: units stated, identity omitted, one file per object.

    ``meta`` (e.g. ``obj_id``, ``name``, ``source``, ``residual_rel``) is written under
    ``object`` / ``provenance`` as given.
    """
    doc: dict = {"format": YAML_FORMAT, "units": "m"}
    obj_meta = {k: meta.pop(k) for k in ("obj_id", "name") if k in meta}
    if obj_meta:
        doc["object"] = obj_meta
    doc["case"] = int(spec.case)  # yaml.safe_dump refuses an IntEnum
    doc["group"] = spec.group_name
    doc["discrete"] = [
        {"R": [_round(r) for r in R], "t_m": _round(t)} for R, t in zip(spec.R[1:], spec.t[1:])
    ]
    doc["continuous"] = (
        {"axis": _round(spec.axis), "point_m": _round(spec.axis_point)}
        if spec.case == SymmetryCase.AXIS
        else None
    )
    doc["sphere"] = (
        {"center_m": _round(spec.sphere_center)} if spec.case == SymmetryCase.SPHERE else None
    )
    if meta:
        doc["provenance"] = meta
    text = (
        "# u6d-bench symmetry spec: symmetries act in the model frame, x -> R x + t.\n"
        "# 'case' and 'group' are derived from the elements and checked on reading.\n"
        + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    )
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text


def spec_from_yaml(source, *, obj=None) -> SymmetrySpec:
    """Read our YAML format from a path or a YAML string."""
    where = None
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source):
        where = Path(source)
        if not where.is_file():
            raise U6DError("symmetry spec file not found", path=where)
        try:
            text = where.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise U6DError(f"cannot read symmetry spec: {e}", path=where) from None
    else:
        text = source
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        line = getattr(getattr(e, "problem_mark", None), "line", None)
        raise U6DError(
            f"not valid YAML: {getattr(e, 'problem', e)}",
            path=where,
            line=None if line is None else line + 1,
        ) from None
    if not isinstance(doc, dict):
        raise U6DError("symmetry spec must be a YAML mapping", path=where, obj=obj)
    if obj is None and isinstance(doc.get("object"), dict):
        obj = doc["object"].get("obj_id", doc["object"].get("name"))
    units = doc.get("units", "m")
    if units not in _UNITS:
        raise U6DError(
            f"unknown units {units!r}", path=where, obj=obj, hint="write units: m (or mm)."
        )
    s = _UNITS[units]

    def err(msg):
        return U6DError(msg, path=where, obj=obj)

    T = []
    for i, el in enumerate(doc.get("discrete") or []):
        if not isinstance(el, dict) or "R" not in el:
            raise err(f"discrete[{i}] must be a mapping with 'R' (3x3) and 't_m' (3)")
        try:
            R = np.asarray(el["R"], dtype=np.float64).reshape(3, 3)
            t = np.asarray(el.get("t_m", el.get("t", [0, 0, 0])), dtype=np.float64).reshape(3)
        except (TypeError, ValueError):
            raise err(f"discrete[{i}]: R must be 3x3 numbers and t_m 3 numbers") from None
        T.append(to_matrix(R, t * s))
    cont = doc.get("continuous")
    sph = doc.get("sphere")
    if sph:
        if not isinstance(sph, dict):
            raise err("sphere must be a mapping with 'center_m'")
        spec = SymmetrySpec.sphere(
            _vec3(sph.get("center_m", sph.get("center")), "sphere.center_m", obj) * s, obj=obj
        )
    elif cont:
        if not isinstance(cont, dict) or "axis" not in cont:
            raise err("continuous must be a mapping with 'axis' and 'point_m'")
        spec = SymmetrySpec.continuous(
            _vec3(cont["axis"], "continuous.axis", obj),
            _vec3(cont.get("point_m", cont.get("point", [0, 0, 0])), "continuous.point_m", obj)
            * s,
            discrete=T or None,
            obj=obj,
        )
    elif T:
        spec = SymmetrySpec.finite(T, obj=obj)
    else:
        spec = SymmetrySpec.none()
    for key, derived in (("case", int(spec.case)), ("group", spec.group_name)):
        if key in doc and doc[key] is not None and str(doc[key]) != str(derived):
            raise err(
                f"'{key}: {doc[key]}' disagrees with the elements, which give {derived}; "
                f"fix the elements or delete the '{key}' line"
            )
    return spec


# ---------------------------------------------------------------------- authors
_AXES = {"x": 0, "y": 1, "z": 2}


def spec_from_authors(d: dict, *, obj=None) -> SymmetrySpec:
    """The authors' per-axis dict: keys x/y/z, values an order n or "inf", axes through 0."""
    if not isinstance(d, dict):
        raise U6DError("authors' symmetry must be a dict with keys x, y, z", obj=obj)
    orders: dict[str, float] = {}
    for k, v in d.items():
        if k not in _AXES:
            raise U6DError(f"unknown axis key {k!r}", obj=obj, hint="use x, y or z.")
        if isinstance(v, str) and v.strip().lower() in ("inf", "infinity"):
            orders[k] = math.inf
            continue
        try:
            n = int(v)
        except (TypeError, ValueError):
            raise U6DError(
                f"axis {k}: order must be an integer or 'inf', got {v!r}", obj=obj
            ) from None
        if n < 0 or n != v:
            raise U6DError(f"axis {k}: order must be a non-negative integer, got {v!r}", obj=obj)
        orders[k] = n
    inf_axes = [k for k, n in orders.items() if n == math.inf]
    if len(inf_axes) >= 2:
        return SymmetrySpec.sphere((0, 0, 0), obj=obj)
    gens = []
    for k, order in orders.items():
        if order not in (0, 1, math.inf):
            e = np.eye(3)[_AXES[k]]
            gens.append(to_matrix(rotation_about_axis(e, 2 * np.pi / order), np.zeros(3)))
    if inf_axes:
        a = np.eye(3)[_AXES[inf_axes[0]]]
        flips = [g for g in gens if (g[:3, :3] @ a) @ a < 0]
        for g in gens:
            if (g[:3, :3] @ a) @ a > 1 - 1e-9:
                continue
            if (g[:3, :3] @ a) @ a > -1 + 1e-9:
                raise U6DError(
                    "a finite axis of order > 2 perpendicular to a continuous axis is not a "
                    "symmetry of any rigid object",
                    obj=obj,
                )
        return SymmetrySpec.continuous(a, (0, 0, 0), discrete=flips or None, obj=obj)
    if not gens:
        return SymmetrySpec.none()
    return SymmetrySpec.finite(gens, obj=obj, generators=True)


def spec_to_authors(spec: SymmetrySpec) -> dict:
    """Express ``spec`` as the authors' x/y/z dict, or raise saying why it cannot."""
    if spec.case == SymmetryCase.NONE:
        return {"x": 1, "y": 1, "z": 1}
    if spec.case == SymmetryCase.SPHERE:
        assert spec.sphere_center is not None  # what makes it case 4
        if np.linalg.norm(spec.sphere_center) > 1e-6:
            raise U6DError(
                "the authors' format puts axes through the model origin; this sphere's centre "
                f"is at {np.round(spec.sphere_center, 6).tolist()} m"
            )
        return {"x": "inf", "y": "inf", "z": "inf"}
    if spec.case == SymmetryCase.AXIS:
        assert spec.axis is not None and spec.axis_point is not None  # case 3
        k = int(np.argmax(np.abs(spec.axis)))
        if abs(abs(spec.axis[k]) - 1) > 1e-6 or np.linalg.norm(spec.axis_point) > 1e-6:
            raise U6DError(
                "the authors' format needs the continuous axis along a model axis through the "
                f"origin; this one is {np.round(spec.axis, 4).tolist()} through "
                f"{np.round(spec.axis_point, 6).tolist()} m"
            )
        axes: dict[str, int | str] = {"x": 1, "y": 1, "z": 1}
        axes["xyz"[k]] = "inf"
        if spec.has_flip:
            from u6d_bench.geometry.transforms import axis_of_rotation

            f = axis_of_rotation(spec.R[1])
            j = int(np.argmax(np.abs(f)))
            if abs(abs(f[j]) - 1) > 1e-6 or np.linalg.norm(spec.t[1]) > 1e-6:
                raise U6DError(
                    "the flip of this D-inf spec is not about a model axis through the origin"
                )
            axes["xyz"[j]] = 2
        return axes
    from u6d_bench.geometry.transforms import axis_of_rotation, rotation_angle

    if np.linalg.norm(spec.t, axis=1).max() > 1e-6:
        raise U6DError("the authors' format needs every symmetry axis through the model origin")
    out = {"x": 1, "y": 1, "z": 1}
    ax = axis_of_rotation(spec.R[1:])
    ang = rotation_angle(spec.R[1:])
    for a, th in zip(ax, ang):
        j = int(np.argmax(np.abs(a)))
        if abs(abs(a[j]) - 1) > 1e-6:
            continue  # generated by the model-axis rotations, or not expressible: checked below
        n = int(round(2 * np.pi / th)) if th > 1e-9 else 1
        out["xyz"[j]] = max(out["xyz"[j]], n)
    back = spec_from_authors(out)
    if not back.is_close(spec, tol_m=1e-6, tol_rad=1e-6):
        raise U6DError(
            f"group {spec.group_name} is not generated by rotations about the model axes "
            "through the origin, so the authors' x/y/z format cannot express it"
        )
    return out


# ---------------------------------------------------------------------- BOP sampling
def bop_symmetry_transformations(
    entry: dict, max_sym_disc_step: float = 0.01, *, obj=None
) -> tuple[np.ndarray, np.ndarray]:
    """The symmetry set the BOP toolkit evaluates MSSD/MSPD over, from a raw entry.

    Written from the definition of ``misc.get_symmetry_transformations`` (toolkit commit
    cea62d6): the identity plus every ``symmetries_discrete`` matrix as given (not
    re-orthonormalised, not deduplicated: a discrete rotation about a continuous axis is
    kept), and, where ``symmetries_continuous`` is present, every discrete element
    composed with ``n = ceil(pi / max_sym_disc_step)`` rotations ``i * 2 pi / n``,
    ``i = 0..n-1`` (the identity included) about each continuous axis, concatenated over
    axes (not composed): ``R = R_c R_d``, ``t = R_c t_d + t_c``.

    Parameters
    ----------
    entry : dict
        One ``models_info.json`` entry (its translations and offsets in the model's
        units, mm for BOP).
    max_sym_disc_step : float
        BOP's parameter (0.01 in every BOP script).

    Returns
    -------
    R : (K, 3, 3) float
    t : (K, 3) float
        In the entry's units, in BOP's order (discrete-major, then axis, then angle).
    """
    if not isinstance(entry, dict):
        raise U6DError(f"models_info entry must be an object, got {type(entry).__name__}", obj=obj)
    Rds, tds = [np.eye(3)], [np.zeros(3)]
    for i, row in enumerate(entry.get("symmetries_discrete") or []):
        try:
            m = np.asarray(row, dtype=np.float64).reshape(4, 4)
        except (TypeError, ValueError):
            raise U6DError(f"symmetries_discrete[{i}] must be 16 numbers, got {row!r}",
                           obj=obj) from None
        Rds.append(m[:3, :3])
        tds.append(m[:3, 3])
    Rd, td = np.array(Rds), np.array(tds)
    cont = entry.get("symmetries_continuous") or []
    if not cont:
        return Rd, td
    n = int(np.ceil(np.pi / max_sym_disc_step))
    angles = np.arange(n) * (2.0 * np.pi / n)
    Rcs, tcs = [], []
    for i, c in enumerate(cont):
        if not isinstance(c, dict) or "axis" not in c:
            raise U6DError(f"symmetries_continuous[{i}] must have an 'axis'", obj=obj)
        a = _vec3(c["axis"], f"symmetries_continuous[{i}].axis", obj)
        off = _vec3(c.get("offset", [0, 0, 0]), f"symmetries_continuous[{i}].offset", obj)
        R = rotation_about_axis(a, angles)
        Rcs.append(R)
        tcs.append(off - R @ off)
    Rc, tc = np.concatenate(Rcs), np.concatenate(tcs)
    R = np.einsum("cij,djk->dcik", Rc, Rd).reshape(-1, 3, 3)
    t = (np.einsum("cij,dj->dci", Rc, td) + tc[None]).reshape(-1, 3)
    return R, t
