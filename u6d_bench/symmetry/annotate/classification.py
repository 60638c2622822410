"""The search: candidate axes -> screened and refined axes -> a verified symmetry group.

Order of work (cheapest decisive test first):

1. sphere: random rotations about the centroid (then about a fitted centre);
2. screen every candidate axis through the centroid with rotations by 2 pi / n
   (n = 2 .. max_order) and by two angles far from every such multiple (continuous test);
3. refine (ICP) and verify what passed, highest order first;
4. one continuous axis -> scan the perpendicular flips -> D-inf or C-inf
   (two -> sphere);
5. finite: scan for flips perpendicular to the main axis, close the generators into a
   group (tolerantly), read its type from size and orders (n, 2n, 12, 24, 60), rebuild it
   exactly, and verify every element; failing elements shrink it to the passing subgroup.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from fractions import Fraction

import numpy as np

from u6d_bench.geometry.transforms import (
    axis_of_rotation,
    random_rotations,
    rotation_about_line,
    rotation_angle,
)
from u6d_bench.symmetry.annotate import candidates as cand
from u6d_bench.symmetry.annotate import groups
from u6d_bench.symmetry.annotate.refinement import (
    icp,
    refine_continuous,
    refine_rotation,
    screw_axis,
)
from u6d_bench.symmetry.annotate.verification import Verifier
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

N_SCREEN = 256
N_PRESCREEN = 64
#: Smallest / largest inertia eigenvalue above which higher moments give the axes.
ISOTROPIC = 0.8
N_REFINE = 600
#: Orders tried when extending a verified group about its own axes.
MAX_EXTEND_ORDER = 12


class OutOfTime(Exception):
    """The time budget ran out; the caller keeps the best result so far."""


@dataclass
class Budget:
    """A deadline shared by the stages of one annotation (seconds on the wall clock)."""

    seconds: float
    start: float = field(default_factory=time.perf_counter)

    def check(self) -> None:
        if time.perf_counter() - self.start > self.seconds:
            raise OutOfTime


@dataclass(frozen=True)
class Axis:
    """One symmetry axis found.

    Attributes
    ----------
    direction : (3,) unit vector; point : (3,) a point on it, metres.
    order : int, or ``inf`` for a continuous axis.
    kind : "rotation", "continuous" or "flip" (a 2-fold axis perpendicular to a
        continuous one).
    residual_m : p98 residual of its generator, metres.
    """

    direction: np.ndarray
    point: np.ndarray
    order: int | float
    kind: str
    residual_m: float


@dataclass(frozen=True, eq=False)
class Classification:
    """The verified result of one search."""

    spec: SymmetrySpec
    axes: tuple[Axis, ...]
    residual_m: float
    complete: bool = True
    note: str = ""
    near_misses: tuple[Axis, ...] = ()


def continuous_test_angles(max_order: int, k: int = 3) -> np.ndarray:
    """Angles (radians) as far as possible from every multiple of 2 pi / n, n <= max_order."""
    fr = sorted({Fraction(p, q) for q in range(1, max_order + 1) for p in range(0, q + 1)})
    gaps = sorted(
        (
            (float(b - a), float(a + b) / 2)
            for a, b in zip(fr[:-1], fr[1:])
            if float(a + b) / 2 <= 0.5
        ),
        reverse=True,
    )
    return np.array([2 * np.pi * m for _, m in gaps[:k]])


@dataclass
class _State:
    """The best classification so far (returned when the time budget runs out)."""

    best: Classification


def _rot(axis, point, angle):
    return rotation_about_line(axis, point, angle)


def _proj_point(axis, point, c):
    """Point on the line (axis, point) closest to c."""
    return point + axis * ((c - point) @ axis)


def classify(
    verifier: Verifier,
    centroid: np.ndarray,
    *,
    max_order: int = 12,
    budget: Budget,
    extra_axes: np.ndarray | None = None,
    flip_steps: int = 24,
    seed: int = 0,
) -> Classification:
    """Find the symmetry group of the verifier's surface (see the module docstring).

    Parameters
    ----------
    verifier : Verifier
    centroid : (3,) float, metres
        Area centroid of the surface (symmetry axes pass through it).
    max_order : int
        Highest finite order tested; higher orders show as continuous.
    budget : Budget
    extra_axes : (K, 3), optional
        More candidate directions (appearance mode: colour axes, the geometric result).
    flip_steps : int
        Perpendicular directions tried for the flip of a continuous axis.
    seed : int

    Returns
    -------
    Classification (``complete=False`` where the budget ran out).
    """
    state = _State(Classification(SymmetrySpec.none(), (), 0.0, complete=False))
    misses: list[Axis] = []
    try:
        res = _classify(
            verifier, centroid, max_order, budget, extra_axes, flip_steps, seed, state, misses
        )
    except OutOfTime:
        b = state.best
        res = Classification(
            b.spec, b.axes, b.residual_m, complete=False, note="time budget ran out"
        )
    return replace(res, near_misses=_near_misses(misses, res, verifier.screen_tol))


def _near_misses(misses: list[Axis], res: Classification, limit: float) -> tuple[Axis, ...]:
    """Refined axes that failed with a residual below ``limit`` (the screening threshold)
    and are not implied by the result (for review: an "almost" symmetric scan)."""
    out: list[Axis] = []
    for m in sorted(misses, key=lambda m: m.residual_m):
        if m.residual_m >= limit:
            break
        implied = any(
            abs(m.direction @ a.direction) > np.cos(np.radians(6))
            and (a.order == np.inf or (m.order != np.inf and a.order % m.order == 0))
            for a in res.axes
        )
        dup = any(
            abs(m.direction @ o.direction) > np.cos(np.radians(6)) and m.order == o.order
            for o in out
        )
        if not implied and not dup and res.spec.case != SymmetryCase.SPHERE:
            out.append(m)
    return tuple(out[:3])


def _classify(verifier, c0, max_order, budget, extra_axes, flip_steps, seed, state, misses):
    rng = np.random.default_rng(seed)
    probes = verifier.probes.points
    # ---- 1. sphere
    sph = _sphere(verifier, c0, rng)
    if sph is not None:
        return sph
    budget.check()
    # ---- 2. candidates and screening
    val, vec = cand.eigen_axes(probes, c0)
    prim = [
        vec.T,
        cand.normal_peaks(verifier.ref.normals[:8000]),
        cand.extreme_directions(probes, c0),
    ]
    if val[2] > ISOTROPIC * val[0]:
        # Isotropic inertia (T, O, I, near-spheres): the eigenvectors are arbitrary.
        prim.append(cand.moment_extrema(probes, c0))
    if extra_axes is not None and len(extra_axes):
        prim.insert(0, np.asarray(extra_axes, float).reshape(-1, 3))
    axes = cand.dedupe_axes(np.concatenate(prim), 3.0)
    found = _screen_and_verify(verifier, axes, c0, max_order, budget, misses=misses)
    budget.check()
    if not [f for f in found if f.order != np.inf] and not [f for f in found if f.order == np.inf]:
        combos = cand.dedupe_axes(cand.combine(axes, limit=8), 3.0)
        found = _screen_and_verify(
            verifier, combos, c0, max_order, budget, max_refine=3, misses=misses
        )
    # ---- 3. continuous
    cont = [f for f in found if f.order == np.inf]
    if cont:
        a = cont[0]
        for other in cont[1:]:
            if abs(other.direction @ a.direction) < np.cos(np.radians(10)):
                sph = _sphere(verifier, c0, rng, force=True)
                if sph is not None:
                    return sph
        state.best = _continuous_result(a, None)
        budget.check()
        flip = _flip_scan(verifier, a, c0, flip_steps, budget, refine=not verifier.uses_colour)
        return _continuous_result(a, flip)
    finite = [f for f in found if f.order != np.inf]
    if not finite:
        return Classification(SymmetrySpec.none(), (), 0.0)
    # ---- 4. finite
    main = max(finite, key=lambda f: (f.order, -f.residual_m))
    state.best = _cyclic_result(main)
    budget.check()
    nonpar = [f for f in finite if abs(f.direction @ main.direction) < np.cos(np.radians(10))]
    if not nonpar:
        flips = _perp_scan(verifier, main, c0, budget)
        finite = finite + flips
    return _close_and_verify(verifier, finite, main, c0, state, budget)


def _sphere(verifier: Verifier, c0, rng, force: bool = False):
    tol = verifier.tol
    R = random_rotations(3, rng)
    t = c0 - np.einsum("kij,j->ki", R, c0)
    if not force and (verifier.score(R, t, N_SCREEN, 90) > verifier.screen_tol).any():
        return None
    # Least-squares sphere fit: |x|^2 = 2 c.x + k.
    X = verifier.probes.points
    A = np.concatenate([2 * X, np.ones((len(X), 1))], axis=1)
    sol, *_ = np.linalg.lstsq(A, (X * X).sum(axis=1), rcond=None)
    c = sol[:3]
    R = random_rotations(8, rng)
    t = c - np.einsum("kij,j->ki", R, c)
    s = verifier.score(R, t)
    if (s >= tol).any():
        return None
    return Classification(SymmetrySpec.sphere(c), (), float(s.max()))


def _screen_and_verify(
    verifier: Verifier, axes, c0, max_order, budget, max_refine: int = 10, misses=None
) -> list[Axis]:
    """Screen axes through ``c0``; refine the promising ones and find each one's order."""
    tol = verifier.tol
    orders = np.arange(2, max_order + 1)
    cangles = continuous_test_angles(max_order)
    angles = np.concatenate([2 * np.pi / orders, cangles[:2]])
    A = np.repeat(axes, len(angles), axis=0)
    ang = np.tile(angles, len(axes))
    R, t = rotation_about_line(A, c0, ang)
    # Two-stage screen: a few probes weed out most (axis, angle) pairs cheaply.
    s = verifier.score(R, t, N_PRESCREEN, 90)
    keep = s < 1.5 * verifier.screen_tol
    if keep.any():
        s[keep] = verifier.score(R[keep], t[keep], N_SCREEN, 90)
    s = s.reshape(len(axes), len(angles))
    s[:, -2:] = s[:, -2:].max(axis=1, keepdims=True)  # continuous needs both angles
    best = s.min(axis=1)
    found: list[Axis] = []
    known: list[tuple[np.ndarray, float]] = []  # axis lines of the group generated so far
    n_ok = ok_screen = s < verifier.screen_tol
    tries = 0
    for i in np.argsort(best, kind="stable"):
        budget.check()
        if best[i] >= verifier.screen_tol or tries >= max_refine:
            break
        a0 = axes[i]
        # The order the screen suggests: continuous, else the highest passing n.
        if ok_screen[i, -1]:
            want = np.inf
        else:
            want = float(orders[np.flatnonzero(n_ok[i, : len(orders)])[-1]])
        if any(
            abs(a0 @ d) > np.cos(np.radians(6))
            and (o == np.inf or (want != np.inf and o % want == 0))
            for d, o in known
        ):
            continue  # already in the group with at least this order
        tries += 1
        j = int(np.argmin(s[i]))
        if j >= len(orders):
            a, p = refine_continuous(verifier, a0, c0, cangles[0], n=N_REFINE)
            R1, t1 = rotation_about_line(a, p, cangles[0])
        else:
            a, p = refine_rotation(verifier, a0, c0, int(orders[j]), n=N_REFINE)
            R1, t1 = rotation_about_line(a, p, angles[j])
        # Quick reject on the refinement probes before the full order test.
        quick = float(verifier.score(R1[None], t1[None], N_REFINE)[0])
        if quick >= tol:
            if misses is not None:
                order = np.inf if j >= len(orders) else int(orders[j])
                misses.append(Axis(a, p, order, "rotation", quick))
            continue
        axis = _axis_order(verifier, a, p, orders, cangles, misses)
        if axis is not None:
            found.append(axis)
            known = _known_axes(found)
    return _merge_parallel(found)


def _known_axes(found: list[Axis]) -> list[tuple[np.ndarray, float]]:
    """Axis lines (direction, order) of the group the found axes generate."""
    fin = [f for f in found if f.order != np.inf]
    out = [(f.direction, float(f.order)) for f in found]
    if len(fin) >= 2:
        G = groups.close(
            np.array(
                [rotation_about_line(f.direction, f.point, 2 * np.pi / f.order)[0] for f in fin]
            )
        )
        if G is not None and len(G) > 1:
            out += list(zip(axis_of_rotation(G[1:]), groups.orders_of(G[1:]).astype(float)))
    return out


def _axis_order(verifier: Verifier, a, p, orders, cangles, misses=None) -> Axis | None:
    """The verified order of a refined axis: ``inf``, the highest n passing, or None.

    Failed tests are appended to ``misses`` (the best failing order, for review).
    """
    R, t = rotation_about_line(a, p, np.concatenate([cangles, 2 * np.pi / orders]))
    s = verifier.score(R, t)
    ok = s < verifier.tol
    k = len(cangles)
    if misses is not None:
        if not ok[:k].all():
            misses.append(Axis(a, p, np.inf, "continuous", float(s[:k].max())))
        for j in np.flatnonzero(~ok[k:]):
            misses.append(Axis(a, p, int(orders[j]), "rotation", float(s[k + j])))
    if ok[:k].all():
        return Axis(a, p, np.inf, "continuous", float(s[:k].max()))
    passing = np.flatnonzero(ok[k:])
    if len(passing) == 0:
        return None
    j = passing[-1]
    n = int(orders[j])
    # Every power of the generator is checked later (closure); its divisors must pass too.
    div = [jj for jj in range(len(orders)) if n % orders[jj] == 0]
    if not ok[k:][div].all():
        return None
    return Axis(a, p, n, "rotation", float(s[k + j]))


def _merge_parallel(found: list[Axis]) -> list[Axis]:
    """Keep, per axis line, the highest order found (divisors are implied)."""
    out: list[Axis] = []
    for f in sorted(found, key=lambda f: (-f.order, f.residual_m)):
        if any(abs(f.direction @ g.direction) > np.cos(np.radians(6)) for g in out):
            continue
        out.append(f)
    return out


def _continuous_result(a: Axis, flip: Axis | None) -> Classification:
    if flip is None:
        return Classification(SymmetrySpec.continuous(a.direction, a.point), (a,), a.residual_m)
    R, t = rotation_about_line(flip.direction, flip.point, np.pi)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    spec = SymmetrySpec.continuous(a.direction, a.point, discrete=[T])
    return Classification(spec, (a, flip), max(a.residual_m, flip.residual_m))


def _perp_dirs(a: np.ndarray, steps: int, span: float = np.pi) -> np.ndarray:
    F = groups._frame_from_axis(a)
    phi = span * np.arange(steps) / steps
    return np.cos(phi)[:, None] * F[:, 0] + np.sin(phi)[:, None] * F[:, 1]


def _flip_scan(verifier: Verifier, a: Axis, c0, steps, budget, refine=True) -> Axis | None:
    """A 2-fold flip perpendicular to the continuous axis ``a``, through it."""
    tol = verifier.tol
    p = _proj_point(a.direction, a.point, c0)
    dirs = _perp_dirs(a.direction, steps)
    R, t = rotation_about_line(dirs, p, np.pi)
    s = verifier.score(R, t, N_SCREEN, 90)
    for i in np.argsort(s)[:3]:
        budget.check()
        if s[i] > verifier.screen_tol:
            break
        b, q = dirs[i], p
        if refine:
            R1, t1 = icp(verifier, R[i], t[i], n=N_REFINE)
            b1, q1, ang = screw_axis(R1, t1)
            if abs(ang - np.pi) < 0.2:
                b = b1 - a.direction * (a.direction @ b1)
                b /= np.linalg.norm(b)
                # The flip line must cross the continuous axis: keep its height along it.
                q = _proj_point(a.direction, a.point, q1)
        elif 0 < i:
            b = _parabolic_dir(a.direction, dirs, s, i, np.pi)
        Rf, tf = rotation_about_line(b, q, np.pi)
        sc = float(verifier.score(Rf[None], tf[None])[0])
        if sc < tol:
            return Axis(b, q, 2, "flip", sc)
    return None


def _parabolic_dir(a, dirs, s, i, span):
    """Refine a scanned direction (``dirs`` spanning ``span`` about ``a``) by a parabola
    through its neighbours' scores."""
    n = len(dirs)
    if i in (0, n - 1):
        return dirs[i]
    y0, y1, y2 = s[i - 1], s[i], s[i + 1]
    den = y0 - 2 * y1 + y2
    off = 0.0 if den <= 0 else float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
    step = span / n
    F = groups._frame_from_axis(a)
    phi = step * (i + off)
    return np.cos(phi) * F[:, 0] + np.sin(phi) * F[:, 1]


def _perp_scan(verifier: Verifier, main: Axis, c0, budget, steps: int = 60) -> list[Axis]:
    """2-fold axes perpendicular to ``main`` (dihedral groups), refined and verified."""
    tol = verifier.tol
    a = main.direction
    p = _proj_point(a, main.point, c0)
    n = int(main.order)
    # Flips repeat every pi / n about the main axis: scan one period finely.
    dirs = _perp_dirs(a, steps, np.pi / n)
    R, t = rotation_about_line(dirs, p, np.pi)
    s = verifier.score(R, t, N_SCREEN, 90)
    out: list[Axis] = []
    order = np.argsort(s)
    for i in order[:4]:
        budget.check()
        if s[i] > verifier.screen_tol:
            break
        if any(abs(dirs[i] @ f.direction) > np.cos(np.radians(5)) for f in out):
            continue
        b, q = dirs[i], p
        if not verifier.uses_colour:
            R1, t1 = icp(verifier, R[i], t[i], n=N_REFINE)
            b1, q1, ang = screw_axis(R1, t1)
            if abs(ang - np.pi) < 0.2:
                b = b1 - a * (a @ b1)
                b /= np.linalg.norm(b)
                q = _proj_point(a, main.point, q1)
        else:
            b = _parabolic_dir(a, dirs, s, i, np.pi / n)
        Rf, tf = rotation_about_line(b, q, np.pi)
        sc = float(verifier.score(Rf[None], tf[None])[0])
        if sc < tol:
            out.append(Axis(b, q, 2, "rotation", sc))
            break  # one flip and the main axis generate the dihedral group
    return out


def _cyclic_result(main: Axis) -> Classification:
    n = int(main.order)
    R, t = rotation_about_line(main.direction, main.point, 2 * np.pi * np.arange(n) / n)
    spec = SymmetrySpec.finite(_T(R, t), generators=True)
    return Classification(spec, (main,), main.residual_m)


def _T(R, t):
    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, t, 1.0
    return T


def _close_and_verify(verifier: Verifier, axes: list[Axis], main: Axis, c0, state, budget):
    """Close the found axes into a group, rebuild it exactly, verify every element, and
    try to extend it (a higher order about one of its axes)."""
    if len(axes) == 1:
        return state.best
    gens = [rotation_about_line(f.direction, f.point, 2 * np.pi / f.order) for f in axes]
    gens_R, gens_t = np.array([g[0] for g in gens]), np.array([g[1] for g in gens])
    center = groups.fixed_point(gens_R, gens_t, _proj_point(main.direction, main.point, c0))
    result = None
    E = _verified_group(verifier, gens_R, center, budget)
    while E is not None:
        t = groups.translations_for(E, center)
        s = verifier.score(E, t)
        E, t, s = _identity_first(E, t, s)
        result = Classification(
            SymmetrySpec.finite(_T(E, t), generators=True),
            tuple(_summarise_axes(E, t, s, center)),
            float(s.max()),
        )
        if len(E) > len(state.best.spec.R):
            state.best = result
        budget.check()
        extra = _extension(verifier, E, center)
        if extra is None:
            break
        bigger = _verified_group(verifier, np.concatenate([E, extra[None]]), center, budget)
        if bigger is None or len(bigger) <= len(E):
            break
        E = bigger
    return result or state.best


def _verified_group(verifier: Verifier, gens_R, center, budget) -> np.ndarray | None:
    """Exact group generated by ``gens_R`` about ``center`` whose elements all verify;
    failing elements shrink it to the subgroup of the passing ones."""
    tol = verifier.tol
    G = groups.close(gens_R)
    E = None if G is None else groups.exact_group(G)
    for _ in range(3):
        if E is None:
            return None
        budget.check()
        s = verifier.score(E, groups.translations_for(E, center))
        bad = (s >= tol) & (rotation_angle(E) > 1e-9)
        if not bad.any():
            return E
        G = groups.close(E[~bad])
        if G is None or len(G) != (~bad).sum():
            return None
        E = groups.exact_group(G)
    return None


def _extension(verifier: Verifier, E, center) -> np.ndarray | None:
    """A rotation of higher order about one of the group's axes that verifies, or None.

    O and I are maximal finite rotation groups; T can only grow into O (its 2-fold axes
    becoming 4-fold); cyclic and dihedral groups can grow about any of their axes.
    """
    kind, _ = groups.group_type(E)
    if kind in ("O", "I", "?"):
        return None
    keep = rotation_angle(E) > 1e-6
    dirs = axis_of_rotation(E[keep])
    orders = groups.orders_of(E[keep])
    lines: list[tuple[np.ndarray, int]] = []
    for k in np.argsort(-orders, kind="stable"):
        if all(abs(dirs[k] @ d) < np.cos(np.radians(5)) for d, _ in lines):
            lines.append((dirs[k], int(orders[k])))
    Rl, tl = [], []
    for d, m in lines:
        for f in (2,) if kind == "T" else (2, 3, 5):
            if m * f <= MAX_EXTEND_ORDER and (kind != "T" or m == 2):
                R, t = rotation_about_line(d, center, 2 * np.pi / (m * f))
                Rl.append(R)
                tl.append(t)
    if not Rl:
        return None
    Rs, ts = np.array(Rl), np.array(tl)
    quick = verifier.score(Rs, ts, N_SCREEN, 90) < verifier.screen_tol
    if not quick.any():
        return None
    Rs, ts = Rs[quick], ts[quick]
    s = verifier.score(Rs, ts)
    j = int(np.argmin(s))
    return Rs[j] if s[j] < verifier.tol else None


def _identity_first(E, t, s):
    order = np.argsort(rotation_angle(E), kind="stable")
    return E[order], t[order], s[order]


def _summarise_axes(E, t, s, center) -> list[Axis]:
    """Distinct axis lines of a finite group with the highest order about each."""
    keep = rotation_angle(E) > 1e-6
    dirs = axis_of_rotation(E[keep])
    orders = groups.orders_of(E[keep])
    res = s[keep]
    out: list[Axis] = []
    for k in np.argsort(-orders, kind="stable"):
        d = cand.canonical(dirs[k])[0]
        if any(abs(d @ f.direction) > np.cos(np.radians(5)) for f in out):
            continue
        same = np.abs(dirs @ d) > np.cos(np.radians(5))
        out.append(Axis(d, center.copy(), int(orders[k]), "rotation", float(res[same].max())))
    return out
