"""Exact minimisation over a continuous symmetry axis (IADD case 3, exact MSSD).

For a symmetry axis (unit ``a`` through ``p0``) and one discrete element ``D``, every
evaluation point's distance between the estimate and the ground truth turned by ``theta``
about the axis is, in the ground truth's model frame and an axis-aligned basis
``(e1, e2, a)``,

    d_i(theta)^2 = || u_i - Rot_a(theta) v_i ||^2 = C_i - 2 (alpha_i cos theta + beta_i sin theta)
                 = h_i + 4 rho_i sin^2((theta - phi_i) / 2)

with ``u_i = P_g^-1 P_e x_i - p0`` and ``v_i = D x_i - p0``: a sinusoid in theta. Two
objectives are minimised over theta in [0, 2 pi):

* ``"mean"``: ``f = mean_i d_i`` (IADD);
* ``"max"``:  ``F = max_i d_i^2`` (exact MSSD; the square keeps it semiconvex).

Both are *semiconvex*: each ``d_i`` is the distance from a point to a point moving on a
circle of radius ``r_i = |v_i,perp|`` at unit angular speed, so ``d_i'' >= -r_i`` (and
``>= -|u_i,perp|``) in the distributional sense (kinks are convex); ``(d_i^2)'' >=
-2 rho_i``. Hence from any evaluated angle ``s`` with value ``f(s)`` and (sub)derivative
``f'(s)``, ``f(theta) >= f(s) + f'(s)(theta - s) + m (theta - s)^2 / 2`` where ``m`` is a
lower bound of ``f''`` on the interval (globally ``-mean_i min(|u_perp|, |v_perp|)``;
tighter per interval from the closed form ``d'' = -rho (rho x^2 - C x + rho) / d^3`` with
``x = cos(theta - phi)`` ranging over the interval); each point's own minimum over an
interval gives a further, first-order bound. A vectorised branch and bound over intervals
of the circle (seeded by the closed-form minimiser of the mean squared distance and a few
Newton steps; a discrete element whose per-point minima over the whole circle cannot beat
the best value is dropped at once) uses these quadratic minorants (two per interval, one
from each end) to prune intervals whose lower bound is above the best value minus the
tolerance,
and splits the others at the minimiser of their lower envelope (a Newton-like step,
bisection every third round so that intervals always shrink). It stops when every interval
is pruned, i.e. the returned value is the global minimum to within ``tol`` (plus
floating-point rounding of the evaluations). A last Newton step and the final value use
the cancellation-free form ``|u - Rot v|``.
"""

from __future__ import annotations

import warnings

import numpy as np

from u6d_bench.errors import U6DWarning

#: Initial grid of angles (plus the closed-form minimiser of the mean squared distance).
GRID = 8
#: Newton steps from the seed before branch and bound ("mean" objective).
NEWTON_STEPS = 3
#: Safety cap on branch-and-bound rounds (each round halves or better every interval
#: at least every third round; typical problems finish in under 10).
MAX_ROUNDS = 200
_TWO_PI = 2.0 * np.pi


def axis_basis(axis: np.ndarray) -> np.ndarray:
    """Orthonormal (3, 3) matrix with rows ``e1, e2, a`` (right-handed, ``a`` last)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    helper = np.eye(3)[np.argmin(np.abs(a))]
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.stack([e1, e2, a])


class AxisProblems:
    """A stack of 1-D problems: rows of (u, v) coordinates in the axis basis.

    Parameters
    ----------
    U : (P, N, 3) float
        ``u_i`` for each problem (estimate side), axis basis.
    V : (P, N, 3) float
        ``v_i`` for each problem (ground-truth side, before the turn), axis basis.
    """

    def __init__(self, U: np.ndarray, V: np.ndarray):
        u1, u2, u3 = U[..., 0], U[..., 1], U[..., 2]
        v1, v2, v3 = V[..., 0], V[..., 1], V[..., 2]
        self.U, self.V = U, V
        self.alpha = u1 * v1 + u2 * v2
        self.beta = u2 * v1 - u1 * v2
        ru2 = u1 * u1 + u2 * u2
        rv2 = v1 * v1 + v2 * v2
        dz = u3 - v3
        self.C = dz * dz + ru2 + rv2
        self.rho = np.sqrt(ru2 * rv2)
        self.lip = np.sqrt(np.minimum(ru2, rv2))  # per-point Lipschitz / concavity modulus

    def __len__(self) -> int:
        return len(self.C)

    # ------------------------------------------------------------------ evaluation
    def eval_fast(self, rows, theta, kind: str, second: bool = False):
        """Value and a (sub)derivative at ``theta`` (one angle per row); optionally f''."""
        c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
        al, be = self.alpha[rows], self.beta[rows]
        Pc = al * c
        Pc += be * s  # P = alpha cos + beta sin
        dd = self.C[rows] - 2.0 * Pc
        np.maximum(dd, 0.0, out=dd)
        half_ddp = al * s
        half_ddp -= be * c  # (d^2)' / 2
        if kind == "mean":
            g = np.sqrt(dd)
            gp = np.divide(half_ddp, g, out=np.zeros_like(g), where=g > 0)
            if not second:
                return g.mean(axis=1), gp.mean(axis=1)
            # d'' = ((d^2)''/2 - d'^2) / d with (d^2)''/2 = P.
            Pc -= gp * gp
            gpp = np.divide(Pc, g, out=np.zeros_like(g), where=g > 0)
            return g.mean(axis=1), gp.mean(axis=1), gpp.mean(axis=1)
        k = np.argmax(dd, axis=1)
        r = np.arange(len(k))
        return dd[r, k], 2.0 * half_ddp[r, k]

    def eval_precise(self, rows, theta, kind: str):
        """Value, derivative and second derivative without cancellation (|u - Rot v|)."""
        c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
        U, V = self.U[rows], self.V[rows]
        w1 = V[..., 0] * c - V[..., 1] * s
        w2 = V[..., 0] * s + V[..., 1] * c
        e1, e2, e3 = U[..., 0] - w1, U[..., 1] - w2, U[..., 2] - V[..., 2]
        dd = e1 * e1 + e2 * e2 + e3 * e3
        ddp = 2.0 * (U[..., 0] * w2 - U[..., 1] * w1)
        ddpp = 2.0 * (U[..., 0] * w1 + U[..., 1] * w2)
        if kind == "mean":
            g = np.sqrt(dd)
            with np.errstate(divide="ignore", invalid="ignore"):
                gp = np.where(g > 0, 0.5 * ddp / g, 0.0)
                gpp = np.where(g > 0, (0.5 * ddpp - gp * gp) / g, 0.0)
            return g.mean(axis=1), gp.mean(axis=1), gpp.mean(axis=1)
        k = np.argmax(dd, axis=1)
        r = np.arange(len(k))
        return dd[r, k], ddp[r, k], ddpp[r, k]

    # ------------------------------------------------------------------ curvature bounds
    def crude_curvature(self, kind: str) -> np.ndarray:
        """A lower bound of the objective's second derivative valid everywhere, (P,)."""
        if kind == "mean":
            return -self.lip.mean(axis=1)
        return -2.0 * self.rho.max(axis=1)

    def lipschitz(self, kind: str) -> np.ndarray:
        """A Lipschitz constant of the objective in theta, (P,)."""
        if kind == "mean":
            return self.lip.mean(axis=1)
        return 2.0 * self.rho.max(axis=1)

    def interval_bounds(self, rows, a, b, kind: str):
        """Lower bounds on [a, b] (width <= pi): of the objective's f'' and of f itself.

        With ``P = alpha cos theta + beta sin theta = rho cos(theta - phi)`` ranging over
        ``[P_lo, P_hi]`` on the interval, ``d'' = -(P^2 - C P + rho^2) / (C - 2 P)^1.5``
        (convex numerator in ``P``: its max is at an end), floored by ``-min(|u_perp|,
        |v_perp|)`` which also covers the kink where ``d = 0``.
        """
        al, be, rho = self.alpha[rows], self.beta[rows], self.rho[rows]
        ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
        cb, sb = np.cos(b)[:, None], np.sin(b)[:, None]
        Pa, Pb = al * ca + be * sa, al * cb + be * sb
        # rho sin(phi - a) and rho sin(b - phi): both >= 0 iff phi lies in [a, b].
        Sa, Sb = be * ca - al * sa, al * sb - be * cb
        P_hi = np.where((Sa >= 0) & (Sb >= 0), rho, np.maximum(Pa, Pb))
        P_lo = np.where((Sa <= 0) & (Sb <= 0), -rho, np.minimum(Pa, Pb))
        C = self.C[rows]
        # Per-point minima over the interval: a second, first-order lower bound.
        dmin = np.maximum(C - 2.0 * P_hi, 0.0)
        if kind == "max":
            return (2.0 * P_lo).min(axis=1), dmin.max(axis=1)
        lip = self.lip[rows]
        rho2 = rho * rho
        qmax = np.maximum(P_lo * (P_lo - C), P_hi * (P_hi - C)) + rho2
        s_div = C - 2.0 * np.where(qmax > 0, P_hi, P_lo)
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -qmax / (s_div * np.sqrt(s_div))
        bound = np.where(s_div > 0, np.maximum(bound, -lip), -lip)
        return bound.mean(axis=1), np.sqrt(dmin).mean(axis=1)

    def circle_bound(self, kind: str) -> np.ndarray:
        """Per-point minima over the whole circle: a lower bound of each problem, (P,)."""
        dmin = np.maximum(self.C - 2.0 * self.rho, 0.0)
        return np.sqrt(dmin).mean(axis=1) if kind == "mean" else dmin.max(axis=1)


def _envelope(h, fa, fb, da, db, m):
    """Min over tau in [0, h] of max(q_a, q_b) and its argmin (tau from the left end)."""
    def qa(t):
        return fa + da * t + 0.5 * m * t * t

    def qb(t):
        return fb + db * (t - h) + 0.5 * m * (t - h) ** 2

    slope = da - db + m * h
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = -(fa - fb + db * h - 0.5 * m * h * h) / slope
        tva = np.where(m > 0, -da / m, np.nan)
        tvb = np.where(m > 0, h - db / m, np.nan)
    cands = np.stack([np.zeros_like(h), h, tx, tva, tvb])
    valid = np.isfinite(cands) & (cands >= 0) & (cands <= h)
    cands = np.where(valid, cands, 0.0)
    vals = np.where(valid, np.maximum(qa(cands), qb(cands)), np.inf)
    k = np.argmin(vals, axis=0)
    r = np.arange(len(h))
    return vals[k, r], cands[k, r]


def _objective_tol(U, tol_d, kind):
    """Tolerance on the objective for a tolerance ``tol_d`` on the distance (metres)."""
    if kind == "mean":
        return tol_d
    # F = d^2: an error e in F is an error of about e / (2 d) in d.
    return tol_d * (2.0 * np.sqrt(np.maximum(U, 0.0)) + tol_d)


def minimise(problems: AxisProblems, group: np.ndarray, n_groups: int, kind: str, tol):
    """Global minimum over theta of each problem's objective, shared per group.

    Parameters
    ----------
    problems : AxisProblems
    group : (P,) int
        The pose each problem belongs to; the result is the min over a group's problems.
    n_groups : int
    kind : "mean" or "max"
    tol : float or (P,) float
        Absolute tolerance on the distance, metres (for "max" it is converted to one on
        the squared distance at the current best value).

    Returns
    -------
    best : (n_groups,) float
        Global minimum of the objective (for "max": of the max squared distance).
    theta : (P,) float
        Each problem's best angle; ``value`` (P,) its objective there.
    """
    P = len(problems)
    tol = np.broadcast_to(np.asarray(tol, dtype=np.float64), (P,)).copy()
    rows0 = np.arange(P)
    lip = problems.lipschitz(kind)
    # Seed: the minimiser of the mean squared distance (closed form).
    seed = np.arctan2(problems.beta.sum(axis=1), problems.alpha.sum(axis=1)) % _TWO_PI
    if kind == "mean":
        # Whole problems whose circle-wide bound cannot beat the seed (e.g. a wrong flip)
        # are dropped before any further work.
        val, d1, d2 = problems.eval_fast(rows0, seed, kind, second=True)
        U = np.full(n_groups, np.inf)
        np.minimum.at(U, group, val)
        cb = problems.circle_bound(kind)
        live = np.flatnonzero(cb < U[group] - _objective_tol(U[group], tol, kind))
        # Safeguarded Newton from the seed: a near-optimal value to prune with.
        theta = seed.copy()
        for _ in range(NEWTON_STEPS):
            step = np.where(d2 > 0, -d1 / np.where(d2 > 0, d2, 1.0), -0.1 * np.sign(d1))
            cand = theta[live] + np.clip(step[live], -0.5, 0.5)
            fc, d1c, d2c = problems.eval_fast(live, cand, kind, second=True)
            ok = fc < val[live]
            sel = live[ok]
            theta[sel], val[sel], d1[sel], d2[sel] = cand[ok], fc[ok], d1c[ok], d2c[ok]
        theta %= _TWO_PI
        np.minimum.at(U, group, val)
        live = np.flatnonzero(cb < U[group] - _objective_tol(U[group], tol, kind))
        # The Newton point and three more a quarter turn apart start the intervals.
        offs = np.array([0.0, np.pi / 2, np.pi, 3 * np.pi / 2])
        n0 = len(offs)
        th = theta[live, None] + offs[None]
        rows = np.repeat(live, n0)
        f = np.empty((len(live), n0))
        d = np.empty((len(live), n0))
        f[:, 0], d[:, 0] = val[live], d1[live]
        if len(live):
            fr, dr = problems.eval_fast(np.repeat(live, n0 - 1), th[:, 1:].reshape(-1), kind)
            f[:, 1:], d[:, 1:] = fr.reshape(-1, n0 - 1), dr.reshape(-1, n0 - 1)
    else:
        grid = _TWO_PI * np.arange(GRID) / GRID
        th = np.sort(np.concatenate([np.tile(grid, (P, 1)), seed[:, None]], axis=1), axis=1)
        rows = np.repeat(rows0, GRID + 1)
        f, d = problems.eval_fast(rows, th.reshape(-1), kind)
        f, d = f.reshape(P, -1), d.reshape(P, -1)
        k = np.argmin(f, axis=1)
        val = f[rows0, k]
        theta = th[rows0, k]
        U = np.full(n_groups, np.inf)
        np.minimum.at(U, group, val)
    # Intervals between consecutive angles (cyclic).
    th_next = np.concatenate([th[:, 1:], th[:, :1] + _TWO_PI], axis=1)
    iv_p = rows.copy()
    a, b = th.reshape(-1), th_next.reshape(-1)
    fa, fb = f.reshape(-1), np.concatenate([f[:, 1:], f[:, :1]], axis=1).reshape(-1)
    da, db = d.reshape(-1), np.concatenate([d[:, 1:], d[:, :1]], axis=1).reshape(-1)
    m = problems.crude_curvature(kind)[iv_p]
    tight = np.zeros(len(a), dtype=bool)
    for rnd in range(MAX_ROUNDS):
        h = b - a
        lb, tc = _envelope(h, fa, fb, da, db, m)
        thr = U[group[iv_p]] - _objective_tol(U[group[iv_p]], tol[iv_p], kind)
        # Lipschitz safety net: an interval this narrow cannot hide a value below thr.
        net = 0.5 * lip[iv_p] * h > _objective_tol(U[group[iv_p]], tol[iv_p], kind)
        keep = (lb < thr) & net
        if keep.any() and (~tight[keep]).any():
            redo = np.flatnonzero(keep & ~tight)
            m_t, lb_pp = problems.interval_bounds(iv_p[redo], a[redo], b[redo], kind)
            m[redo] = np.maximum(m[redo], m_t)
            tight[redo] = True
            lb[redo], tc[redo] = _envelope(h[redo], fa[redo], fb[redo], da[redo], db[redo], m[redo])
            lb[redo] = np.maximum(lb[redo], lb_pp)
            keep = (lb < thr) & net
        if not keep.any():
            break
        sel = np.flatnonzero(keep)
        iv_p = iv_p[sel]
        a, b, fa, fb, da, db, m, h, tc = (x[sel] for x in (a, b, fa, fb, da, db, m, h, tc))
        if rnd % 3 == 2:
            tc = 0.5 * h
        tc = np.clip(tc, 0.01 * h, 0.99 * h)
        s = a + tc
        fs, ds = problems.eval_fast(iv_p, s, kind)
        better = fs < val[iv_p]
        if better.any():
            # Several intervals of one problem may improve in the same round: keep the best.
            order = np.argsort(fs[better])[::-1]
            pb, fsb, sb = iv_p[better][order], fs[better][order], s[better][order]
            val[pb] = fsb
            theta[pb] = sb % _TWO_PI
            np.minimum.at(U, group[pb], fsb)
        # Children inherit the parent's curvature bound (valid on any sub-interval).
        iv_p = np.concatenate([iv_p, iv_p])
        a, b = np.concatenate([a, s]), np.concatenate([s, b])
        fa, fb = np.concatenate([fa, fs]), np.concatenate([fs, fb])
        da, db = np.concatenate([da, ds]), np.concatenate([ds, db])
        m = np.concatenate([m, m])
        tight = np.zeros(len(a), dtype=bool)
    else:
        warnings.warn(
            U6DWarning(
                f"axis minimisation stopped after {MAX_ROUNDS} rounds with {len(a)} open "
                "intervals; the values returned are upper bounds"
            ),
            stacklevel=3,
        )
    return U, theta, val


def polish(problems: AxisProblems, theta: np.ndarray, kind: str, rows=None):
    """Cancellation-free value at ``theta`` (one per row), after one guarded Newton step
    for "mean". ``rows`` (default: all) selects the problems; ``theta`` matches them."""
    rows = np.arange(len(problems)) if rows is None else rows
    f0, g1, g2 = problems.eval_precise(rows, theta, kind)
    if kind != "mean":
        return f0, theta
    with np.errstate(divide="ignore", invalid="ignore"):
        step = np.where(g2 > 0, -g1 / g2, 0.0)
    step = np.clip(step, -1e-3, 1e-3)
    th1 = theta + step
    f1 = problems.eval_precise(rows, th1, kind)[0]
    better = f1 < f0
    return np.where(better, f1, f0), np.where(better, th1, theta)
