"""Human summary, JSON form and file output of an annotation."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.symmetry.annotate.annotator import Annotation, Options
from u6d_bench.symmetry.annotate.classification import Classification
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

FORMATS = ("yaml", "bop", "authors")
CASES = {
    SymmetryCase.NONE: "no symmetry",
    SymmetryCase.FINITE: "finite group",
    SymmetryCase.AXIS: "continuous axis",
    SymmetryCase.SPHERE: "sphere",
}


def _fmt_vec(v, scale=1.0, digits=4) -> str:
    return "[" + ", ".join(f"{x * scale:+.{digits}f}" for x in np.asarray(v)) + "]"


def describe(c: Classification, diameter_m: float) -> list[str]:
    """Lines describing one classification (group, axes, residuals)."""
    spec = c.spec
    size = f"|G| = {len(spec.R)}" if spec.case <= SymmetryCase.FINITE else "infinite"
    lines = [f"{spec.group_name} (case {spec.case}: {CASES[spec.case]}, {size})"]
    if spec.case == SymmetryCase.SPHERE:
        lines.append(f"  centre {_fmt_vec(spec.sphere_center, 1000, 2)} mm")
    by_order: dict = {}
    for a in c.axes:
        by_order.setdefault((a.kind, a.order), []).append(a)
    for (kind, order), group in sorted(by_order.items(), key=lambda kv: -float(kv[0][1])):
        name = "C-inf" if order == math.inf else f"C{order}"
        label = "flip" if kind == "flip" else name
        first = group[0]
        worst = max(a.residual_m for a in group) / diameter_m
        if len(group) == 1:
            lines.append(
                f"  {label} axis {_fmt_vec(first.direction)} through "
                f"{_fmt_vec(first.point, 1000, 2)} mm, residual {100 * worst:.2f}% of diameter"
            )
            continue
        # every axis of the kind (a D2's three C2 axes), each with its own residual
        lines.append(f"  {len(group)} x {label} axes, worst residual {100 * worst:.2f}% of "
                     "diameter:")
        for a in group:
            lines.append(
                f"    {_fmt_vec(a.direction)} through {_fmt_vec(a.point, 1000, 2)} mm, "
                f"residual {100 * a.residual_m / diameter_m:.2f}%"
            )
    for m in c.near_misses:
        name = "C-inf" if m.order == math.inf else f"C{m.order}"
        lines.append(
            f"  near miss: {name} about {_fmt_vec(m.direction)}, residual "
            f"{100 * m.residual_m / diameter_m:.2f}% of diameter (above tolerance)"
        )
    if not c.complete:
        lines.append(f"  status: unknown/partial ({c.note}): best result so far")
    return lines


def summary(a: Annotation, options: Options) -> str:
    """Short human summary of one annotation.

    The first line is the group written to the spec (the appearance group where colour was
    checked, else the shape's); the next line is the other one, so the two are never
    confused.
    """
    name = display_name(a.path)
    geo = describe(a.geometric, a.diameter_m)
    margin = margin_text(a)
    if a.appearance is None:
        out = [f"{name}: {geo[0]}: written (shape only); {margin}"]
        out.append(f"  appearance: not checked ({a.colour_note})")
        out += geo[1:]
    else:
        app = describe(a.appearance, a.diameter_m)
        out = [f"{name}: {app[0]}: written (appearance, {a.colour_note}); {margin}"]
        if a.appearance.spec.group_name != a.geometric.spec.group_name:
            out.append(
                f"  shape alone: {geo[0]}; the colours rule out the rest "
                "(--texture off writes the shape's group)"
            )
            out += app[1:]
            out.append("  shape-alone axes:")
            out += ["  " + line for line in geo[1:]]
        else:
            out.append("  shape alone: the same group")
            out += app[1:]
    out.append(f"  units: {a.units_note}")
    how = "--tol-rel given" if a.tol_note in ("", "given") else a.tol_note
    out.append(
        f"  tolerance {a.tol_rel * 100:g}% of the diameter "
        f"({a.tol_rel * a.diameter_m * 1000:.3f} mm): {how}"
    )
    out.append(
        f"  diameter {a.diameter_m * 1000:.2f} mm, {a.n_faces} faces, time {a.time_s:.2f} s"
    )
    out += [f"  note: {n}" for n in a.notes]
    return "\n".join(out)


def display_name(path: Path | None) -> str:
    """The file name, with its folder where the stem is generic
    (``005_tomato_soup_can/textured.obj``, not ``textured.obj``)."""
    from u6d_bench.symmetry.annotate.batch import object_name

    if path is None:
        return "mesh"
    name = object_name(Path(path))
    return path.name if name == path.stem else f"{name}/{path.name}"


def margin_text(a: Annotation) -> str:
    """How close the call was, for the headline: the written group's residual against
    the tolerance (both in % of the diameter), and the near miss closest to passing (an
    axis that would have added symmetry at a slightly larger tolerance).

    Examples: ``residual 2.27% vs tolerance 2.5% (margin 0.23); no near miss``,
    ``no symmetry within 1%; closest miss: C2 axis at 1.80% (0.80 over)``.
    """
    c = a.appearance or a.geometric
    tol = 100 * a.tol_rel
    if c.spec.case == SymmetryCase.NONE:
        text = f"no symmetry within {tol:g}%"
    else:
        r = 100 * c.residual_m / a.diameter_m
        text = f"residual {r:.2f}% vs tolerance {tol:g}% (margin {tol - r:.2f})"
    if c.near_misses:
        m = min(c.near_misses, key=lambda m: m.residual_m)
        name = "C-inf" if m.order == math.inf else f"C{m.order}"
        r = 100 * m.residual_m / a.diameter_m
        over = f"{r - tol:.2f} over" if r >= tol else "under it, but not in a verified group"
        text += f"; closest miss: {name} axis at {r:.2f}% ({over})"
    else:
        text += "; no near miss"
    return text


def classification_dict(c: Classification, diameter_m: float) -> dict:
    spec = c.spec
    return {
        "group": spec.group_name,
        "case": int(spec.case),  # a plain int: YAML writers refuse enums
        "order": len(spec.R) if spec.case <= SymmetryCase.FINITE else "inf",
        "residual_rel": round(c.residual_m / diameter_m, 6),
        "complete": c.complete,
        "note": c.note,
        "axes": [
            {
                "direction": [round(float(x), 6) for x in ax.direction],
                "point_m": [round(float(x), 7) for x in ax.point],
                "order": "inf" if ax.order == math.inf else int(ax.order),
                "kind": ax.kind,
                "residual_rel": round(ax.residual_m / diameter_m, 6),
            }
            for ax in c.axes
        ],
        "near_misses": [
            {
                "direction": [round(float(x), 6) for x in m.direction],
                "order": "inf" if m.order == math.inf else int(m.order),
                "residual_rel": round(m.residual_m / diameter_m, 6),
            }
            for m in c.near_misses
        ],
        "bop": spec.to_bop(),
    }


def to_dict(a: Annotation, options: Options) -> dict:
    """Machine-readable form (``--json``)."""
    return {
        "path": None if a.path is None else str(a.path),
        "units": a.units,
        "units_note": a.units_note,
        "diameter_m": round(a.diameter_m, 7),
        "tol_rel": a.tol_rel,
        "tol_note": a.tol_note,
        "n_faces": a.n_faces,
        "time_s": round(a.time_s, 3),
        "complete": a.complete,
        "colour": a.colour_note,
        "geometric": classification_dict(a.geometric, a.diameter_m),
        "appearance": None
        if a.appearance is None
        else classification_dict(a.appearance, a.diameter_m),
        "shipped": "appearance" if a.appearance is not None else "geometric",
        "written_group": a.spec.group_name,
        "notes": list(a.notes),
    }


def provenance(a: Annotation, options: Options) -> dict:
    """What the YAML's provenance block records."""
    from u6d_bench import __version__

    out = {
        "tool": f"u6d-annotate-symmetry {__version__}",
        "source": a.path.name if a.path else None,
        "units_assumed": a.units,
        "tol_rel": a.tol_rel,
        "max_order": options.max_order,
        "seed": options.seed,
        "geometric": a.geometric.spec.group_name,
        "appearance": None if a.appearance is None else a.appearance.spec.group_name,
        "residual_rel": round((a.appearance or a.geometric).residual_m / a.diameter_m, 6),
        "complete": a.complete,
    }
    return out


def bop_entry(a: Annotation, base: dict | None = None) -> dict:
    """A ``models_info.json`` entry (mm): size fields (kept from ``base`` if given, else
    from the mesh) and the shipped spec's symmetry fields (replacing any old ones)."""
    entry = {
        k: v
        for k, v in (base or {}).items()
        if k not in ("symmetries_discrete", "symmetries_continuous", "u6d_sphere_center")
    }
    if not base:
        entry["diameter"] = round(a.diameter_m * 1000.0, 6)
    if not base and a.bounds_m is not None:
        lo = a.bounds_m[0] * 1000.0
        size = (a.bounds_m[1] - a.bounds_m[0]) * 1000.0
        for k, ax in enumerate("xyz"):
            entry[f"min_{ax}"] = round(float(lo[k]), 6)
            entry[f"size_{ax}"] = round(float(size[k]), 6)
    entry.update(a.spec.to_bop())
    return entry


def snap_to_model_axes(spec: SymmetrySpec, tol_m: float, tol_deg: float = 1.0) -> SymmetrySpec:
    """The same spec with axes snapped onto the model axes through the origin, where they
    lie within ``tol_deg`` and ``tol_m`` of them (an annotation from random surface
    samples is never exact); unchanged otherwise.
    """
    from u6d_bench.geometry.transforms import orthonormalize, to_matrix

    eps = np.radians(tol_deg)
    if spec.case == SymmetryCase.SPHERE:
        assert spec.sphere_center is not None  # what makes it case 4
        if np.linalg.norm(spec.sphere_center) < tol_m:
            return SymmetrySpec.sphere((0, 0, 0))
        return spec
    if spec.case == SymmetryCase.AXIS:
        assert spec.axis is not None and spec.axis_point is not None  # case 3
        k = int(np.argmax(np.abs(spec.axis)))
        if np.linalg.norm(np.cross(spec.axis, np.eye(3)[k])) > eps:
            return spec
        if np.linalg.norm(spec.axis_point) > tol_m:
            return spec
        flips = []
        for R in spec.R[1:]:
            S = _snap_rotation(R, eps)
            if S is None:
                return spec
            flips.append(to_matrix(S, np.zeros(3)))
        return SymmetrySpec.continuous(np.eye(3)[k], (0, 0, 0), discrete=flips or None)
    snapped = []
    for R, t in zip(spec.R[1:], spec.t[1:]):
        S = _snap_rotation(R, eps)
        if S is None or np.linalg.norm(t) > tol_m:
            return spec
        snapped.append(to_matrix(orthonormalize(S), np.zeros(3)))
    return SymmetrySpec.finite(snapped, generators=True) if snapped else spec


def _snap_rotation(R: np.ndarray, eps: float) -> np.ndarray | None:
    """The signed permutation matrix within ``eps`` (radians) of R, or None."""
    S = np.zeros((3, 3))
    S[np.arange(3), np.argmax(np.abs(R), axis=1)] = np.sign(
        R[np.arange(3), np.argmax(np.abs(R), axis=1)]
    )
    if abs(np.linalg.det(S) - 1) > 1e-9 or np.abs(S - R).max() > eps:
        return None
    return S


def render(
    spec: SymmetrySpec,
    fmt: str,
    *,
    meta: dict | None = None,
    entry: dict | None = None,
    diameter_m: float = 0.0,
):
    """The spec as text in ``fmt`` (yaml | bop | authors)."""
    if fmt == "yaml":
        return spec.to_yaml(**(meta or {}))
    if fmt == "bop":
        return json.dumps(entry if entry is not None else spec.to_bop(), indent=2) + "\n"
    if fmt == "authors":
        try:
            return json.dumps(snap_to_model_axes(spec, 0.005 * diameter_m).to_authors()) + "\n"
        except U6DError as e:
            raise U6DError(
                f"cannot write the authors' x/y/z format: {e.message}",
                hint="use --format yaml or bop (they take any axis), or align the model's "
                "axes with its symmetry axes first.",
            ) from None
    raise U6DError(f"unknown format {fmt!r}", hint="use yaml, bop or authors.")


def write(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as e:
        raise U6DError(f"cannot write: {e.strerror}", path=path) from None
