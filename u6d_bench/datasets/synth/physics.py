"""Cluttered piles settled by a rigid-body engine (MuJoCo, the ``physics`` extra).

GraspNet's scenes are piles of about ten objects that touch, lean on and occlude each
other; BlenderProc, which the paper used for its synthetic part, settles such piles with
Bullet. Here MuJoCo does the same: the objects start in a loose cloud above a small
patch of the table (random orientations, bounding spheres apart) and fall under gravity
until every body is at rest. Collision shapes are the meshes' convex hulls (MuJoCo's
rule for mesh geoms), so non-convex parts (a mug's handle, an F outline) can rest on
each other's hulls with a small gap, never inside each other.

The result depends only on the seed and MuJoCo's version (recorded in the manifest):
MuJoCo is deterministic for the same model and build.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.datasets.synth.layout import Placement
from u6d_bench.datasets.synth.objects import get_object
from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import orthonormalize, random_rotations

#: Simulation step (s) and the longest settling time (s).
TIMESTEP_S = 0.002
MAX_SECONDS = 6.0
#: The tray that keeps the falling cloud together: a ring of wall segments, removed once
#: the pile is at rest so that what leans on it slides into a natural pose.
WALL_SEGMENTS = 12
TRAY_MARGIN_M = 0.06
#: A pile is at rest when no body moves faster than this (m/s and rad/s).
REST_SPEED = 2e-3


def engine_version() -> str | None:
    """``"mujoco X.Y.Z"`` where MuJoCo is installed, else None."""
    try:
        import mujoco
    except ImportError:
        return None
    return f"mujoco {mujoco.__version__}"


def _require_mujoco():
    try:
        import mujoco
    except ImportError:
        raise U6DError(
            "the cluttered presets settle their piles with MuJoCo, which is not installed",
            hint='pip install "u6d-bench[physics]" (or pass --layout rules for the '
                 "rule-based layout).",
        ) from None
    return mujoco


def _mjcf(obj_ids: list[int], starts: list[tuple[np.ndarray, np.ndarray]],
          tray_radius_m: float) -> str:
    """The MJCF model: a table plane, a tray wall (removed later), one body per object."""
    assets, bodies = [], []
    walls = []
    for i in range(WALL_SEGMENTS):
        a = 2.0 * np.pi * i / WALL_SEGMENTS
        half = tray_radius_m * np.tan(np.pi / WALL_SEGMENTS) + 0.01
        walls.append(
            f'<geom name="wall{i}" type="box" size="0.01 {half:.6g} 0.15" '
            f'pos="{(tray_radius_m + 0.01) * np.cos(a):.6g} '
            f'{(tray_radius_m + 0.01) * np.sin(a):.6g} 0.15" euler="0 0 {a:.9g}"/>')
    for k, (oid, (R, t)) in enumerate(zip(obj_ids, starts)):
        mesh = get_object(oid).mesh
        v = " ".join(f"{x:.9g}" for x in np.asarray(mesh.vertices).ravel())
        f = " ".join(str(int(i)) for i in np.asarray(mesh.faces).ravel())
        assets.append(f'<mesh name="m{k}" vertex="{v}" face="{f}" inertia="convex"/>')
        q = _quat_wxyz(R)
        bodies.append(
            f'<body name="b{k}" pos="{t[0]:.9g} {t[1]:.9g} {t[2]:.9g}" '
            f'quat="{q[0]:.12g} {q[1]:.12g} {q[2]:.12g} {q[3]:.12g}"><freejoint/>'
            f'<geom type="mesh" mesh="m{k}" density="500"/></body>'
        )
    return (
        '<mujoco><compiler angle="radian"/>'
        f'<option timestep="{TIMESTEP_S}" integrator="implicitfast"/>'
        # Rolling friction (condim 6) stops balls and discs from rolling off the pile.
        '<default><geom friction="0.9 0.01 0.002" condim="6" solref="0.005 1"/></default>'
        f'<asset>{"".join(assets)}</asset>'
        '<worldbody><geom type="plane" size="2 2 0.1"/>'
        f'{"".join(walls)}'
        f'{"".join(bodies)}</worldbody></mujoco>'
    )


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _starts(obj_ids: list[int], rng: np.random.Generator, spread_m: float):
    """Random orientations, positions in a column over a disc, bounding spheres apart."""
    radii = [float(np.linalg.norm(get_object(o).mesh.vertices, axis=1).max()) for o in obj_ids]
    Rs = random_rotations(len(obj_ids), rng)
    centres: list[np.ndarray] = []
    for r in radii:
        z = r + 0.005
        while True:
            for _ in range(40):
                rho = spread_m * np.sqrt(rng.random())
                phi = rng.uniform(0.0, 2.0 * np.pi)
                c = np.array([rho * np.cos(phi), rho * np.sin(phi), z + rng.uniform(0, 0.02)])
                if all(np.linalg.norm(c - q) >= r + rq + 0.003
                       for q, rq in zip(centres, radii)):
                    centres.append(c)
                    break
            else:
                z += 0.03
                continue
            break
    return [(Rs[k], centres[k]) for k in range(len(obj_ids))], radii


def _run_to_rest(mujoco, model, data) -> None:
    for step in range(int(MAX_SECONDS / TIMESTEP_S)):
        mujoco.mj_step(model, data)
        if step > 100 and step % 25 == 0 and np.abs(data.qvel).max() < REST_SPEED:
            return


def settle_pile(
    obj_ids: list[int], rng: np.random.Generator, *, spread_m: float = 0.09
) -> tuple[list[Placement], float]:
    """Drop objects onto the table z = 0 and let them settle into a pile.

    Parameters
    ----------
    obj_ids : list of int
    rng : numpy Generator
        Draws the starting orientations and positions.
    spread_m : float
        Radius of the disc the objects start over, metres (small: they touch).

    Returns
    -------
    placements : list of Placement (in ``obj_ids`` order), model -> world poses
    region_radius_m : float
        Radius of the disc about the origin that holds every object's footprint.
    """
    mujoco = _require_mujoco()
    starts, _ = _starts(obj_ids, rng, spread_m)
    model = mujoco.MjModel.from_xml_string(_mjcf(obj_ids, starts, spread_m + TRAY_MARGIN_M))
    data = mujoco.MjData(model)
    _run_to_rest(mujoco, model, data)
    walls = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"wall{i}")
             for i in range(WALL_SEGMENTS)]
    model.geom_contype[walls] = 0
    model.geom_conaffinity[walls] = 0
    _run_to_rest(mujoco, model, data)
    out = []
    reach = 0.0
    for k, oid in enumerate(obj_ids):
        R = np.array(data.xmat[k + 1]).reshape(3, 3)
        t = np.array(data.xpos[k + 1])
        # Body frame = model frame: MuJoCo keeps the asset's vertex coordinates there
        # (it moves the geom, not the body, to the mesh's centre of mass).
        R = orthonormalize(R[None])[0]
        hull = np.asarray(get_object(oid).mesh.convex_hull.vertices) @ R.T + t
        lo_z = float(hull[:, 2].min())
        if lo_z < -0.002:  # pragma: no cover - a body that fell through the table
            raise U6DError(f"physics settling failed: object {oid} is {-lo_z * 1000:.1f} mm "
                           "below the table", obj=oid, hint="try another seed.")
        xy = hull[:, :2]
        c = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
        r = float(np.linalg.norm(xy - c, axis=1).max())
        reach = max(reach, float(np.linalg.norm(c)) + r)
        out.append(Placement(oid, R, t, r, c))
    return out, reach
