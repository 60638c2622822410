"""Procedural training shapes: hundreds of varied objects for training 3DCor.

The benchmark's twelve training objects (ids 1-12) are far too few for a network to learn
geometry that transfers to unseen objects. This module draws as many shapes as asked
from five families, each from its own random stream ``(PROCEDURAL_SEED, obj_id)``, so a
shape depends on its id only (same id, same mesh, in any process):

- ``superquadric``: ``(|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1`` with
  random semi-axes and exponents (boxes, pillows, spindles, octahedra and all between),
  an icosphere's vertices moved radially onto the surface (watertight);
- ``extrusion``: a random star-shaped polygon (5-12 corners) extruded (watertight);
- ``revolved``: a random smooth (r, z) profile revolved about z (watertight);
- ``union``: 2-4 overlapping convex primitives (boxes, cylinders, balls, cones,
  capsules); the faces of each that lie inside another are dropped, so the model holds
  only the outer surface (valid, not watertight along the seams);
- each shape may then be ``bent`` (about a transverse axis, curvature up to 1 / its
  length) and/or ``dented`` (1-4 smooth dents pushed in along the normals).

Ids start at :data:`PROCEDURAL_BASE_ID` (1001), clear of the benchmark's 1-22. The
unseen-object protocol holds: a drawn shape that comes within :data:`MIN_NOVEL_DISTANCE`
(scale-free chamfer distance, :func:`shape_distance`) of any novel object (13-22), at any
scale, is rejected and redrawn from the same stream. Symmetries follow from the
construction (a superquadric with distinct semi-axes is D2, a revolved profile C-inf, a
deformed, extruded or united shape C1), and appearance is a random colour (the
texture comes from :mod:`.textures`, as for the other objects).
"""

from __future__ import annotations

import colorsys
from functools import cache

import numpy as np

from u6d_bench.datasets.synth.objects import (
    ROUND_SECTIONS,
    SynthObject,
    _box_spec,
    _centred,
    extrude,
    object_ids,
)
from u6d_bench.errors import U6DError
from u6d_bench.symmetry.spec import SymmetrySpec

PROCEDURAL_BASE_ID = 1001
#: The most procedural shapes one set may hold.
MAX_PROCEDURAL = 100_000
PROCEDURAL_SEED = 20261218
FAMILIES = ("superquadric", "extrusion", "revolved", "union")
#: Scale-free chamfer distance (fraction of the RMS radius) below which a drawn shape
#: counts as a (scaled) copy of a novel object and is redrawn.
MIN_NOVEL_DISTANCE = 0.06
#: Principal-moment difference beyond which a novel object is not compared in full.
MOMENT_GATE = 0.12
#: Points per shape for :func:`shape_distance`.
DISTANCE_POINTS = 256
#: Draws of one id before giving up (never reached in practice).
MAX_TRIES = 20


# ---------------------------------------------------------------------- families
def _superquadric(rng):
    import trimesh

    axes = np.sort(rng.uniform(0.015, 0.075, size=3))
    # distinct semi-axes (>= 8 % apart): the symmetry is exactly D2
    axes = axes * np.array([1.0, 1.08, 1.08**2]) ** (np.arange(3) > 0)
    axes = rng.permutation(axes)
    e1, e2 = rng.uniform(0.25, 1.6, size=2)
    ico = trimesh.creation.icosphere(subdivisions=3)
    d = np.asarray(ico.vertices)
    a, b, c = axes
    f = (np.abs(d[:, 0] / a) ** (2 / e2) + np.abs(d[:, 1] / b) ** (2 / e2)) ** (e2 / e1) + np.abs(
        d[:, 2] / c
    ) ** (2 / e1)
    r = f ** (-e1 / 2.0)
    mesh = trimesh.Trimesh(d * r[:, None], ico.faces, process=True)
    return _centred(mesh), _box_spec(2 * axes), f"superquadric abc {_mm(axes)} e {e1:.2f},{e2:.2f}"


def _star_polygon(rng, n: int, radius: float) -> np.ndarray:
    ang = np.sort(rng.uniform(0, 2 * np.pi, size=n))
    # keep corners at least a fifth of the mean spacing apart: no slivers
    gaps = np.diff(np.append(ang, ang[0] + 2 * np.pi))
    gaps = np.maximum(gaps, 0.2 * 2 * np.pi / n)
    ang = np.cumsum(np.concatenate([[0.0], gaps[:-1]])) * (2 * np.pi / gaps.sum())
    rad = radius * rng.uniform(0.35, 1.0, size=n)
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def _extrusion(rng):
    n = int(rng.integers(5, 13))
    poly = _star_polygon(rng, n, rng.uniform(0.03, 0.07))
    h = rng.uniform(0.015, 0.12)
    mesh = _centred(extrude(poly, h))
    return mesh, SymmetrySpec.none(), f"star {n}-gon extruded {1000 * h:.0f} mm"


def _revolved(rng):
    import trimesh

    k = int(rng.integers(3, 7))
    h = rng.uniform(0.04, 0.16)
    z = np.linspace(0.0, h, k + 2)
    r = rng.uniform(0.012, 0.05, size=k + 2)
    # a smooth profile: interpolate the knots with a cubic through 24 samples
    zz = np.linspace(0.0, h, 24)
    rr = np.clip(np.interp(zz, z, r) + 0.0, 0.006, None)
    prof = np.vstack([[0.0, 0.0], np.column_stack([rr, zz]), [0.0, h]])
    mesh = trimesh.creation.revolve(prof, sections=ROUND_SECTIONS)
    return _centred(mesh), SymmetrySpec.continuous((0, 0, 1)), f"revolved {k}-knot profile"


def _primitive(rng):
    import trimesh

    kind = ("box", "cylinder", "ball", "cone", "capsule")[int(rng.integers(5))]
    if kind == "box":
        m = trimesh.creation.box(extents=rng.uniform(0.015, 0.09, size=3))
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=rng.uniform(0.01, 0.04),
                                      height=rng.uniform(0.02, 0.12), sections=32)
    elif kind == "ball":
        m = trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(0.012, 0.04))
    elif kind == "cone":
        m = trimesh.creation.cone(radius=rng.uniform(0.015, 0.045),
                                  height=rng.uniform(0.03, 0.1), sections=32)
        m.apply_translation(-m.bounds.mean(axis=0))
    else:
        m = trimesh.creation.capsule(height=rng.uniform(0.02, 0.08),
                                     radius=rng.uniform(0.01, 0.03), count=[8, 24])
    return kind, m


def _inside_convex(mesh, p: np.ndarray, margin: float = 1e-4) -> np.ndarray:
    """(P,) bool: points strictly inside a convex mesh (all face planes)."""
    n = np.asarray(mesh.face_normals)
    o = np.asarray(mesh.triangles_center)
    return np.all(np.einsum("pfk,fk->pf", p[:, None, :] - o[None], n) < -margin, axis=1)


def _union(rng):
    import trimesh

    from u6d_bench.geometry.transforms import rotation_about_axis

    k = int(rng.integers(2, 5))
    parts, kinds = [], []
    for i in range(k):
        kind, m = _primitive(rng)
        m = m.subdivide_to_size(0.006, max_iter=6)
        ax = rng.normal(size=3)
        R = rotation_about_axis(ax / np.linalg.norm(ax), rng.uniform(0, np.pi))
        T = np.eye(4)
        T[:3, :3] = R
        if i:  # attach to a random surface point of the parts so far: they overlap
            prev = parts[int(rng.integers(len(parts)))]
            T[:3, 3] = prev.vertices[int(rng.integers(len(prev.vertices)))]
        m.apply_transform(T)
        parts.append(m)
        kinds.append(kind)
    kept = []
    for i, m in enumerate(parts):
        centre_in = np.zeros(len(m.faces), dtype=bool)
        for j, other in enumerate(parts):
            if i != j:
                centre_in |= _inside_convex(other, np.asarray(m.triangles_center))
        sub = m.submesh([np.flatnonzero(~centre_in)], append=True)
        kept.append(sub)
    mesh = trimesh.util.concatenate(kept)
    return _centred(mesh), SymmetrySpec.none(), "union of " + "+".join(kinds)


def _bend(mesh, rng):
    """Bend along the longest extent about a transverse axis (dense vertices first)."""
    v = np.asarray(mesh.vertices).copy()
    ext = np.ptp(v, axis=0)
    a = int(np.argmax(ext))  # along this axis
    b = (a + 1 + int(rng.integers(2))) % 3  # bent towards this one
    kappa = rng.uniform(0.4, 1.0) / ext[a] * rng.choice([-1.0, 1.0])
    s, x = v[:, a], v[:, b]
    theta = s * kappa
    v[:, a] = (1.0 / kappa - x) * np.sin(theta)
    v[:, b] = 1.0 / kappa - (1.0 / kappa - x) * np.cos(theta)
    mesh.vertices = v
    return mesh


def _dent(mesh, rng):
    v = np.asarray(mesh.vertices).copy()
    n = np.asarray(mesh.vertex_normals)
    size = float(np.ptp(v, axis=0).max())
    for _ in range(int(rng.integers(1, 5))):
        c = v[int(rng.integers(len(v)))]
        sigma = size * rng.uniform(0.06, 0.15)
        depth = sigma * rng.uniform(0.3, 0.7)
        w = np.exp(-np.sum((v - c) ** 2, axis=1) / (2 * sigma**2))
        v = v - depth * w[:, None] * n
    mesh.vertices = v
    return mesh


def _mm(x) -> str:
    return "x".join(f"{1000 * float(e):.0f}" for e in x)


# ---------------------------------------------------------------------- shape distance
def _normalised_points(mesh, n: int = DISTANCE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(sparse (n, 3), dense (16 n, 3)) surface samples, centred on the dense mean, scaled
    to unit RMS radius, in their principal-axes frame (seeded: same mesh, same points)."""
    from trimesh.sample import sample_surface

    p, _ = sample_surface(mesh, 17 * n, seed=0)
    c = p.mean(axis=0)
    p = (p - c) / np.sqrt(np.mean(np.sum((p - c) ** 2, axis=1)))
    _, vecs = np.linalg.eigh(p.T @ p)
    p = p @ vecs
    return p[:n], p[n:]


@cache
def _cube_rotations() -> np.ndarray:
    """The 24 proper rotations that permute and flip the coordinate axes."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((-1.0, 1.0), repeat=3):
            R = np.zeros((3, 3))
            R[np.arange(3), perm] = signs
            if np.linalg.det(R) > 0:
                out.append(R)
    return np.stack(out)


def shape_distance(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], *,
                   icp_starts: int = 3, icp_iterations: int = 15) -> float:
    """Scale-free chamfer distance between two shapes' normalised points.

    ``a`` and ``b`` come from :func:`_normalised_points` (centred, unit RMS radius,
    principal axes; a sparse and a dense sample). The distance is the symmetric mean
    distance from each sparse sample to the other's dense one (so sampling noise stays
    ~0.02-0.03), at the best alignment: principal axes are defined up to sign and, for
    equal moments (a square bar, a disc), up to a rotation, so the 24 axis-aligned
    rotations are tried and the best ``icp_starts`` of them refined by rigid ICP.
    About 0.02-0.03 for a shape and a scaled, rotated copy; 0.1-0.5 between different
    shapes.
    """
    from scipy.spatial import cKDTree

    (sa, da), (sb, db) = a, b
    ta, tb = cKDTree(da), cKDTree(db)

    def chamfer(R):
        return 0.5 * (tb.query(sa @ R.T)[0].mean() + ta.query(sb @ R)[0].mean())

    starts = sorted((chamfer(R), k) for k, R in enumerate(_cube_rotations()))
    best = starts[0][0]
    for _, k in starts[:icp_starts]:
        R = _cube_rotations()[k]
        for _ in range(icp_iterations):
            q = sa @ R.T
            nn = db[tb.query(q)[1]]
            # Kabsch: the rotation (no translation: both are centred) mapping q onto nn
            u, _, vt = np.linalg.svd(nn.T @ q)
            D = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
            R = (u @ D @ vt) @ R
        best = min(best, chamfer(R))
    return float(best)


@cache
def novel_shape_points() -> tuple[tuple[int, np.ndarray], ...]:
    """Normalised points of every novel benchmark object (ids 13-22)."""
    from u6d_bench.datasets.synth.objects import get_object

    return tuple((i, _normalised_points(get_object(i).mesh)) for i in object_ids("novel"))


def _moments(p: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    return np.mean(p[1] ** 2, axis=0)  # principal second moments (sum 1), ascending


def nearest_novel(mesh) -> tuple[int, float]:
    """(obj_id, distance) of the novel object closest to ``mesh`` (:func:`shape_distance`).

    Novel objects whose principal second moments differ from the shape's by more than
    :data:`MOMENT_GATE` (absolute, of a unit total) cannot be within a small chamfer
    distance and are given distance inf without the 24-rotation test (a prefilter only:
    the test itself decides for every object that passes the gate).
    """
    p = _normalised_points(mesh)
    m = _moments(p)
    d = [(shape_distance(p, q) if np.abs(_moments(q) - m).max() < MOMENT_GATE else np.inf, i)
         for i, q in novel_shape_points()]
    dist, oid = min(d)
    return oid, dist


# ---------------------------------------------------------------------- objects
_BUILDERS = {"superquadric": _superquadric, "extrusion": _extrusion, "revolved": _revolved,
             "union": _union}


def _draw(rng):
    family = FAMILIES[int(rng.integers(len(FAMILIES)))]
    mesh, spec, source = _BUILDERS[family](rng)
    bend, dent = rng.random() < 0.3, rng.random() < 0.25
    deform = [w for w, on in (("bent", bend), ("dented", dent)) if on]
    if deform:  # dense vertices first, so the deformation is smooth
        mesh = mesh.subdivide_to_size(0.008, max_iter=8)
    if bend:
        mesh = _bend(mesh, rng)
    if dent:
        mesh = _dent(mesh, rng)
    if deform:
        spec = SymmetrySpec.none()
        mesh = _centred(mesh)
        source += ", " + " and ".join(deform)
    return family + ("_" + "_".join(deform) if deform else ""), mesh, spec, source


def _dense_enough(mesh) -> bool:
    return len(mesh.faces) >= 4 and float(mesh.area) > 0 and np.isfinite(mesh.vertices).all()


@cache
def procedural_object(obj_id: int) -> SynthObject:
    """The procedural training shape with this id (>= :data:`PROCEDURAL_BASE_ID`)."""
    obj_id = int(obj_id)
    if not PROCEDURAL_BASE_ID <= obj_id < PROCEDURAL_BASE_ID + MAX_PROCEDURAL:
        raise U6DError(
            f"{obj_id} is not a procedural shape id",
            obj=obj_id,
            hint=f"procedural ids are {PROCEDURAL_BASE_ID}-"
            f"{PROCEDURAL_BASE_ID + MAX_PROCEDURAL - 1}.",
        )
    rng = np.random.default_rng([PROCEDURAL_SEED, obj_id])
    tries = 0
    for _ in range(MAX_TRIES):
        tries += 1
        name, mesh, spec, source = _draw(rng)
        if not _dense_enough(mesh):
            continue
        near, dist = nearest_novel(mesh)
        if dist >= MIN_NOVEL_DISTANCE:
            break
    else:  # pragma: no cover - the families are far from the novel objects
        raise U6DError(f"no procedural shape far enough from the novel objects for id {obj_id}")
    h, s, v = rng.uniform(0, 1), rng.uniform(0.25, 0.9), rng.uniform(0.35, 0.95)
    color = np.array(colorsys.hsv_to_rgb(h, s, v))
    source += f" (draw {tries}; nearest novel object {near} at {dist:.3f})"
    return SynthObject(obj_id, f"proc_{name}", "train", "procedural", mesh, spec, color, source)


def procedural_ids(count: int) -> list[int]:
    """Ids of the first ``count`` procedural shapes."""
    if isinstance(count, bool) or not 1 <= int(count) <= MAX_PROCEDURAL:
        raise U6DError(
            f"procedural object count must be 1-{MAX_PROCEDURAL}, got {count!r}",
            hint="e.g. --objects procedural:300",
        )
    return list(range(PROCEDURAL_BASE_ID, PROCEDURAL_BASE_ID + int(count)))
