"""Scene layout: objects in stable resting poses on a table, cameras on a hemisphere.

World frame: the table is the plane z = 0, z up, the scene centred on the origin. An
object's pose is one of its quasi-static stable poses (``trimesh.poses``, sampled by
their probability of landing in them when dropped), turned about the vertical by a
random angle and moved to a spot whose footprint circle keeps a clear gap to every
other object's, so that no two objects touch or overlap.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from u6d_bench.datasets.synth.objects import SynthObject, get_object
from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis
from u6d_bench.symmetry.spec import SymmetryCase

#: Ignore stable poses less likely than this (balanced on a tiny hull facet).
MIN_POSE_PROBABILITY = 0.01
#: Fraction of the placement disc that footprint circles may cover.
FILL = 0.4


@dataclass(frozen=True, eq=False)
class Placement:
    """An object resting on the table.

    Parameters
    ----------
    obj_id : int
    R : (3, 3) float
        Model -> world rotation.
    t : (3,) float
        Model -> world translation, metres.
    radius_m : float
        Radius of the footprint circle (the vertical projection's enclosing circle).
    center : (2,) float
        Centre of that circle on the table, metres.
    """

    obj_id: int
    R: np.ndarray
    t: np.ndarray
    radius_m: float
    center: np.ndarray


#: Decimals to which pose probabilities are compared: equal faces (a box's, an extrusion's
#: front and back) come out of trimesh equal only up to rounding, in an order that the
#: CPU's floating point decides.
PROBABILITY_DECIMALS = 9


def _rest_on_plane(T: np.ndarray, vertices: np.ndarray) -> None:
    """Set each transform's height so that the lowest vertex touches z = 0 (in place)."""
    z = np.einsum("vj,nj->nv", np.asarray(vertices, dtype=np.float64), T[:, 2, :3])
    T[:, 2, 3] = -z.min(axis=1)


def canonical_stable_poses(
    T: np.ndarray, p: np.ndarray, vertices: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Stable poses in an order and form that do not depend on floating-point noise.

    trimesh returns tied poses (equally likely resting faces) in an order, and each pose
    with a turn about the vertical, that rounding decides; scenes drawn from them then
    differ between machines for the same seed. Here each pose is turned about z so that
    the first model axis (x, else y) with a horizontal image points along world +x, moved
    so that the model origin is above the world origin and the lowest vertex touches
    z = 0, and the poses are sorted by probability (rounded to
    :data:`PROBABILITY_DECIMALS`), ties by the model-frame direction that points down.

    Parameters
    ----------
    T : (n, 4, 4) float
        Resting transforms model -> world (any order, any turn about z).
    p : (n,) float
        Their probabilities.
    vertices : (V, 3) float
        The mesh's vertices, metres (to rest the lowest exactly on the plane).

    Returns
    -------
    T : (n, 4, 4) float
    p : (n,) float
        Rounded, in the new order (not renormalised).
    """
    T = np.array(T, dtype=np.float64, copy=True).reshape(-1, 4, 4)
    p = np.round(np.asarray(p, dtype=np.float64), PROBABILITY_DECIMALS)
    R = T[:, :3, :3]
    # world images of the model's x and y axes: columns 0 and 1 of R
    img_x, img_y = R[:, :2, 0], R[:, :2, 1]
    use_x = np.linalg.norm(img_x, axis=1) > 1e-3
    ref = np.where(use_x[:, None], img_x, img_y)
    yaw = np.arctan2(ref[:, 1], ref[:, 0])
    c, s_ = np.cos(-yaw), np.sin(-yaw)
    Rz = np.zeros((len(T), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s_, s_, c, 1.0
    R = Rz @ R
    T[:, :3, :3] = R
    T[:, :3, 3] = 0.0
    _rest_on_plane(T, vertices)
    down = np.round(-R[:, 2, :], 4)  # model-frame direction of world -z
    order = np.lexsort((down[:, 2], down[:, 1], down[:, 0], -p))
    return T[order], p[order]


@cache
def stable_poses(obj_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Stable resting transforms (n, 4, 4) on z = 0 and their probabilities (n,).

    Deterministic (no centre-of-mass sampling) and the same on every machine (see
    :func:`canonical_stable_poses`); poses below :data:`MIN_POSE_PROBABILITY` are dropped
    and the rest renormalised. A ball (a spherical symmetry) rests in any orientation:
    64 fixed uniform rotations, equally likely (its tessellation's facets are not meant
    as resting faces).
    """
    import trimesh

    obj = get_object(obj_id)
    if obj.spec.case == SymmetryCase.SPHERE:
        n = 64
        T = np.tile(np.eye(4), (n, 1, 1))
        T[:, :3, :3] = random_rotations(n, np.random.default_rng(obj_id))
        p = np.full(n, 1.0 / n)
        _rest_on_plane(T, obj.mesh.vertices)
    else:
        T, p = trimesh.poses.compute_stable_poses(obj.mesh, n_samples=1, sigma=0.0)
        T, p = canonical_stable_poses(np.asarray(T), np.asarray(p), obj.mesh.vertices)
    keep = p >= MIN_POSE_PROBABILITY
    if not keep.any():
        keep = p >= p.max()
    T, p = T[keep], p[keep]
    return T, p / p.sum()


def _footprint(obj: SynthObject, T: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (2,) and radius of the circle around the resting object's footprint."""
    hull = obj.mesh.convex_hull.vertices @ T[:3, :3].T + T[:3, 3]
    xy = hull[:, :2]
    c = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    return c, float(np.linalg.norm(xy - c, axis=1).max())


def place_objects(
    obj_ids: list[int],
    rng: np.random.Generator,
    *,
    gap_m: float = 0.03,
    max_tries: int = 400,
    fill: float = FILL,
) -> tuple[list[Placement], float]:
    """Drop objects on the table in random stable poses, footprints ``gap_m`` apart.

    ``fill`` is the fraction of the placement disc that footprint circles may cover
    (``gap_m=0`` with a high ``fill`` packs them tightly: the cluttered presets' fallback).

    Returns
    -------
    placements : list of Placement (in ``obj_ids`` order)
    region_radius_m : float
        Radius of the disc about the origin that holds every footprint.
    """
    poses = []
    for oid in obj_ids:
        T_all, p = stable_poses(oid)
        T = T_all[rng.choice(len(p), p=p)]
        yaw = rng.uniform(0.0, 2.0 * np.pi)
        Rz = rotation_about_axis(np.array([0.0, 0.0, 1.0]), yaw)
        T = np.vstack([np.hstack([Rz @ T[:3, :3], (Rz @ T[:3, 3])[:, None]]), [0, 0, 0, 1]])
        c, r = _footprint(get_object(oid), T)
        poses.append((oid, T, c, r))
    radii = np.array([r for *_, r in poses])
    region = max(
        float(np.sqrt(np.sum((radii + gap_m / 2) ** 2) / fill)), float(radii.max()) + gap_m
    )
    for _attempt in range(60):
        centers: list[np.ndarray] = []
        ok = True
        for _oid, _T, _c, r in poses:
            reach = region - r
            for _ in range(max_tries):
                rho = reach * np.sqrt(rng.random())
                phi = rng.uniform(0.0, 2.0 * np.pi)
                p = np.array([rho * np.cos(phi), rho * np.sin(phi)])
                if all(
                    np.linalg.norm(p - q) >= r + rq + gap_m
                    for q, rq in zip(centers, radii[: len(centers)])
                ):
                    centers.append(p)
                    break
            else:
                ok = False
                break
        if ok:
            break
        region *= 1.1
    else:  # pragma: no cover - the region grows until everything fits
        raise U6DError("could not place the objects without overlap")
    out = []
    for (oid, T, c, r), p in zip(poses, centers):
        t = T[:3, 3].copy()
        t[:2] += p - c
        out.append(Placement(oid, T[:3, :3].copy(), t, r, p))
    return out, region


def look_at(
    eye: np.ndarray, target: np.ndarray, roll: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera (OpenCV axes) for a camera at ``eye`` looking at ``target``, z up.

    Returns
    -------
    R_w2c : (3, 3) float
    t_w2c : (3,) float, metres
    """
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(x) < 1e-9:  # looking straight down
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    if roll:
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), roll) @ R
    return R, -R @ eye


def hemisphere_cameras(
    n: int,
    rng: np.random.Generator,
    *,
    region_radius_m: float,
    K: np.ndarray,
    width: int,
    height: int,
    elevation_deg: tuple[float, float] = (40.0, 80.0),
    min_distance_m: float = 0.45,
    max_roll_deg: float = 8.0,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` cameras on a hemisphere over the table, each framing the whole scene.

    Azimuth is uniform, elevation uniform in ``elevation_deg``; the distance is the
    smallest at which the placement disc fits the field of view (foreshortened
    vertically by the elevation), times U(1, 1.25), and at least ``min_distance_m``.
    The camera looks at the origin (jittered by 2 cm) with a small random roll.

    Returns
    -------
    R_w2c : (n, 3, 3) float
    t_w2c : (n, 3) float, metres
    """
    tan_h = (width / 2.0) / K[0, 0]
    tan_v = (height / 2.0) / K[1, 1]
    Rs, ts = [], []
    for _ in range(n):
        az = rng.uniform(0.0, 2.0 * np.pi)
        el = np.radians(rng.uniform(*elevation_deg))
        reach = region_radius_m + 0.03
        d = max(reach / tan_h, reach * np.sin(el) / tan_v, min_distance_m)
        d *= rng.uniform(1.0, 1.25)
        eye = d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        target = np.array([*rng.uniform(-0.02, 0.02, 2), 0.0])
        roll = np.radians(rng.uniform(-max_roll_deg, max_roll_deg))
        R, t = look_at(eye, target, roll)
        Rs.append(R)
        ts.append(t)
    return np.array(Rs), np.array(ts)
