"""The synthetic benchmark's objects: procedural shapes with known symmetries, and scans.

Every object is a watertight (or nearly, for the scans) triangle mesh in metres, centred
on its axis-aligned bounding-box centre (the BOP convention; n-gon prisms on their axis
instead, which for odd n is not the box centre), with a
:class:`~u6d_bench.symmetry.SymmetrySpec` that follows from how it was built: a box is
D2, an n-gon prism Dn, a cone C-inf, a torus D-inf, a ball SO(3), an extrusion of a
polygon without any mirror line C1. The 48-segment "round" shapes deviate from a true
surface of revolution by ``r (1 - cos(pi / 48))`` (0.1 mm for r = 5 cm), far below sensor
noise, so they are declared continuous.

Objects are split into training objects and novel test objects (the unseen-object
protocol: no test object, nor a scaled copy of it, is in the training set).
Appearance is one uniform colour per object, so that the geometric symmetries are also
the visual ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import rotation_about_axis
from u6d_bench.symmetry.spec import SymmetrySpec

ASSETS = Path(__file__).resolve().parent / "assets"
#: Segments used for the round procedural shapes.
ROUND_SECTIONS = 48
OBJECT_SETS = ("train", "novel", "all")
#: "procedural:N": the first N procedural training shapes (ids from 1001, see .shapes).
PROCEDURAL_SET = "procedural"


@dataclass(frozen=True, eq=False)
class SynthObject:
    """One object of the synthetic benchmark.

    Parameters
    ----------
    obj_id : int
        BOP-style 1-based id, stable across releases.
    name : str
    split : str
        "train" or "novel".
    kind : str
        "procedural" (built from ``trimesh.creation``) or "scan" (a shipped mesh).
    mesh : trimesh.Trimesh
        Metres, centred on the bounding-box centre.
    spec : SymmetrySpec
        The construction symmetry, in the model frame.
    color : (3,) float
        Albedo in [0, 1].
    source : str
        How it was made (for ``u6d_synth.json``).
    """

    obj_id: int
    name: str
    split: str
    kind: str
    mesh: object
    spec: SymmetrySpec
    color: np.ndarray
    source: str


# ---------------------------------------------------------------------- geometry helpers
def _triangulate_polygon(poly: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple counter-clockwise polygon: (n-2, 3) int.

    Core trimesh needs an optional engine (earcut, manifold) for this; our outlines are
    a dozen vertices, so the O(n^2) textbook algorithm is plenty.
    """
    idx = list(range(len(poly)))
    tris = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    while len(idx) > 3:
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if cross(a, b, c) <= 1e-12:  # reflex or degenerate corner: not an ear
                continue
            others = [poly[j] for j in idx if j not in (i0, i1, i2)]
            if any(
                cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0 for p in others
            ):
                continue
            tris.append((i0, i1, i2))
            idx.pop(k)
            break
        else:  # pragma: no cover - only for self-intersecting input
            raise U6DError("polygon is not simple; cannot triangulate")
    tris.append(tuple(idx))
    return np.array(tris, dtype=np.int64)


def extrude(poly, height: float):
    """A prism: the counter-clockwise simple polygon ``poly`` (metres) extruded along z.

    Returns a watertight, outward-wound trimesh with z in [-height/2, height/2].
    """
    import trimesh

    poly = np.asarray(poly, dtype=np.float64)
    n = len(poly)
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if area2 < 0:
        poly = poly[::-1]
    tri = _triangulate_polygon(poly)
    h = height / 2.0
    verts = np.vstack(
        [np.column_stack([poly, np.full(n, -h)]), np.column_stack([poly, np.full(n, h)])]
    )
    i = np.arange(n)
    j = (i + 1) % n
    sides = np.vstack([np.column_stack([i, j, j + n]), np.column_stack([i, j + n, i + n])])
    faces = np.vstack([tri[:, ::-1], tri + n, sides])
    return trimesh.Trimesh(verts, faces, process=True)


def _centred(mesh):
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def _T(R, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _rot(axis, angle) -> np.ndarray:
    return rotation_about_axis(np.asarray(axis, dtype=np.float64), angle)


def _dihedral(n: int, mirror_angle: float = 0.0) -> SymmetrySpec:
    """Dn about z: the z rotations by 2 pi / n and a flip about an in-plane line."""
    line = (np.cos(mirror_angle), np.sin(mirror_angle), 0.0)
    gens = [_T(_rot((0, 0, 1), 2 * np.pi / n)), _T(_rot(line, np.pi))]
    return SymmetrySpec.finite(gens, generators=True)


def _box_spec(extents) -> SymmetrySpec:
    """D2 for a generic box, D4 about the axis of two equal sides, O for a cube."""
    e = np.asarray(extents, dtype=np.float64)
    gens = [_T(_rot(ax, np.pi)) for ax in np.eye(3)]
    for k in range(3):
        a, b = [m for m in range(3) if m != k]
        if abs(e[a] - e[b]) < 1e-9:
            gens.append(_T(_rot(np.eye(3)[k], np.pi / 2)))
    return SymmetrySpec.finite(gens, generators=True)


# ---------------------------------------------------------------------- catalogue
def _box(extents):
    import trimesh

    return trimesh.creation.box(extents=extents), _box_spec(extents)


def _prism(radius, height, sections):
    import trimesh

    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    # trimesh's n-gon has a vertex at angle 0, so the x axis is a mirror line.
    return mesh, _dihedral(sections)


def _cylinder(radius, height):
    import trimesh

    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=ROUND_SECTIONS)
    return mesh, SymmetrySpec.continuous((0, 0, 1), discrete=[_T(_rot((1, 0, 0), np.pi))])


def _cone(radius, height):
    import trimesh

    mesh = trimesh.creation.cone(radius=radius, height=height, sections=ROUND_SECTIONS)
    return _centred(mesh), SymmetrySpec.continuous((0, 0, 1))


def _capsule(radius, height):
    import trimesh

    mesh = trimesh.creation.capsule(height=height, radius=radius, count=[16, ROUND_SECTIONS])
    return mesh, SymmetrySpec.continuous((0, 0, 1), discrete=[_T(_rot((1, 0, 0), np.pi))])


def _torus(major, minor):
    import trimesh

    mesh = trimesh.creation.torus(
        major_radius=major, minor_radius=minor, major_sections=ROUND_SECTIONS, minor_sections=16
    )
    return mesh, SymmetrySpec.continuous((0, 0, 1), discrete=[_T(_rot((1, 0, 0), np.pi))])


def _ball(radius):
    import trimesh

    return trimesh.creation.icosphere(subdivisions=3, radius=radius), SymmetrySpec.sphere()


def _revolved(profile):
    """A surface of revolution about z from an (r, z) profile that starts and ends on the axis."""
    import trimesh

    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=ROUND_SECTIONS)
    return _centred(mesh), SymmetrySpec.continuous((0, 0, 1))


def _extruded(outline, height, spec_of_centred: Callable | None = None):
    mesh = _centred(extrude(outline, height))
    spec = SymmetrySpec.none() if spec_of_centred is None else spec_of_centred(mesh)
    return mesh, spec


def _mirror_flip(angle):
    """C2: a 180 degree turn about the in-plane line through the centre at ``angle``."""

    def make(mesh):
        return SymmetrySpec.finite([_T(_rot((np.cos(angle), np.sin(angle), 0), np.pi))])

    return make


def _scan(filename):
    from u6d_bench.geometry.mesh import load_mesh

    mesh = load_mesh(ASSETS / filename, units="mm", process=True)
    return _centred(mesh), SymmetrySpec.none()


# Outlines (metres, counter-clockwise). None has a mirror line unless its spec says so.
_L = [(0, 0), (0.12, 0), (0.12, 0.035), (0.035, 0.035), (0.035, 0.085), (0, 0.085)]
_F = [
    (0, 0), (0.03, 0), (0.03, 0.05), (0.07, 0.05), (0.07, 0.075), (0.03, 0.075),
    (0.03, 0.10), (0.10, 0.10), (0.10, 0.13), (0, 0.13),
]  # fmt: skip
_WEDGE = [(0, 0), (0.11, 0), (0, 0.06)]
# Isosceles trapezoid, symmetric about the y axis once centred.
_TRAPEZOID = [(-0.06, -0.03), (0.06, -0.03), (0.03, 0.03), (-0.03, 0.03)]
_VASE = [(0, 0), (0.03, 0), (0.042, 0.045), (0.03, 0.09), (0.018, 0.11), (0.024, 0.13), (0, 0.13)]
_BOTTLE = [(0, 0), (0.033, 0), (0.034, 0.09), (0.014, 0.12), (0.013, 0.15), (0, 0.15)]

#: obj_id -> (name, split, kind, builder, source)
CATALOGUE: dict[int, tuple[str, str, str, Callable, str]] = {
    1: ("box", "train", "procedural", lambda: _box((0.14, 0.09, 0.045)), "box 140x90x45 mm"),
    2: ("cube", "train", "procedural", lambda: _box((0.065,) * 3), "box 65 mm"),
    3: ("cylinder", "train", "procedural", lambda: _cylinder(0.032, 0.13), "cylinder r32 h130"),
    4: ("cone", "train", "procedural", lambda: _cone(0.045, 0.085), "cone r45 h85"),
    5: ("hex_prism", "train", "procedural", lambda: _prism(0.04, 0.06, 6), "6-gon prism r40 h60"),
    6: ("capsule", "train", "procedural", lambda: _capsule(0.025, 0.075), "capsule r25 h75"),
    7: ("torus", "train", "procedural", lambda: _torus(0.045, 0.016), "torus R45 r16"),
    8: ("l_block", "train", "procedural", lambda: _extruded(_L, 0.04), "unequal L extruded 40"),
    9: ("wedge", "train", "procedural", lambda: _extruded(_WEDGE, 0.05), "scalene wedge 50"),
    10: ("vase", "train", "procedural", lambda: _revolved(_VASE), "revolved vase profile"),
    11: ("mustard_bottle", "train", "scan", lambda: _scan("ycb_006_mustard_bottle.ply"),
         "YCB 006 (CC BY 4.0), decimated"),
    12: ("pitcher", "train", "scan", lambda: _scan("ycb_019_pitcher_base.ply"),
         "YCB 019 (CC BY 4.0), decimated"),
    13: ("square_bar", "novel", "procedural", lambda: _box((0.05, 0.05, 0.15)), "box 50x50x150"),
    14: ("tri_prism", "novel", "procedural", lambda: _prism(0.045, 0.05, 3), "3-gon prism r45"),
    15: ("disc", "novel", "procedural", lambda: _cylinder(0.05, 0.028), "cylinder r50 h28"),
    16: ("ball", "novel", "procedural", lambda: _ball(0.035), "icosphere r35"),
    17: ("bottle", "novel", "procedural", lambda: _revolved(_BOTTLE), "revolved bottle profile"),
    18: ("f_block", "novel", "procedural", lambda: _extruded(_F, 0.035), "F outline extruded 35"),
    19: ("trapezoid", "novel", "procedural",
         lambda: _extruded(_TRAPEZOID, 0.05, _mirror_flip(np.pi / 2)), "isosceles trapezoid"),
    20: ("banana", "novel", "scan", lambda: _scan("ycb_011_banana.ply"),
         "YCB 011 (CC BY 4.0), decimated"),
    21: ("power_drill", "novel", "scan", lambda: _scan("ycb_035_power_drill.ply"),
         "YCB 035 (CC BY 4.0), decimated"),
    22: ("mug", "novel", "scan", lambda: _scan("ycb_025_mug.ply"),
         "YCB 025 (CC BY 4.0), decimated"),
}  # fmt: skip


def _color(obj_id: int) -> np.ndarray:
    """A fixed, well-saturated albedo per id (golden-ratio hues)."""
    import colorsys

    h = (obj_id * 0.618033988749895) % 1.0
    return np.array(colorsys.hsv_to_rgb(h, 0.65, 0.85))


@cache
def get_object(obj_id: int) -> SynthObject:
    """Build (once per process) the object with this id."""
    if obj_id >= 1001:  # procedural training shapes
        from u6d_bench.datasets.synth.shapes import procedural_object

        return procedural_object(obj_id)
    if obj_id not in CATALOGUE:
        raise U6DError(
            f"unknown synthetic object id {obj_id}",
            obj=obj_id,
            hint=f"ids are {min(CATALOGUE)}-{max(CATALOGUE)}.",
        )
    name, split, kind, build, source = CATALOGUE[obj_id]
    mesh, spec = build()
    return SynthObject(obj_id, name, split, kind, mesh, spec, _color(obj_id), source)


def object_ids(object_set: str = "novel") -> list[int]:
    """Ids of an object set: "train", "novel" (the unseen test objects), "all", or
    "procedural:N" (N procedural training shapes, ids 1001..1000+N)."""
    if str(object_set).startswith(PROCEDURAL_SET + ":"):
        from u6d_bench.datasets.synth.shapes import procedural_ids

        count = object_set.split(":", 1)[1]
        if not count.isdigit():
            raise U6DError(f"object set {object_set!r}: N is not a number",
                           hint="e.g. procedural:300")
        return procedural_ids(int(count))
    if object_set not in OBJECT_SETS:
        raise U6DError(
            f"unknown object set {object_set!r}",
            hint=f"use one of {', '.join(OBJECT_SETS)} or {PROCEDURAL_SET}:N.",
        )
    return [i for i, row in CATALOGUE.items() if object_set == "all" or row[1] == object_set]


def load_objects(object_set: str = "novel") -> dict[int, SynthObject]:
    """The objects of a set, keyed by id."""
    return {i: get_object(i) for i in object_ids(object_set)}
