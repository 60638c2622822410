"""Compiled exact IADD over a continuous symmetry axis (numba; the "mean" objective).

Imported only when :func:`u6d_bench.geometry.jit.use_numba` is true. The method is the
branch and bound of :mod:`u6d_bench.metrics.axis` (read its docstring for the math), run
for one pose at a time in a ``prange`` task instead of for all problems at once in numpy:

* the same seed (closed-form minimiser of the mean squared distance + guarded Newton
  steps), the same four start intervals a quarter turn apart, the same two bounds per
  interval (quadratic minorants with a crude, then a tight curvature bound; per-point
  minima), the same split rule (the envelope's argmin, bisection at every third level)
  and Lipschitz safety net, the same circle bound to drop a whole discrete element;
* intervals are processed depth first from a small stack; the "every third round" rule
  uses the interval's depth, which is what the numpy round counter is for every interval
  alive in that round;
* a pose's discrete elements share its best value, and are searched best seed first so
  that the later ones are pruned (or dropped whole) against it;
* the same cancellation-free polish (:func:`u6d_bench.metrics.axis.polish`) at the end.

The result is the global minimum to within the same tolerance; after the polish both
implementations agree to floating-point rounding (measured: ~1e-15 relative), except for
sub-micrometre values, where the fast form's own rounding (``~sqrt(8 eps C)``, ~1e-8 m)
lets either stop at a slightly different angle (differences seen: < 1e-10 m). Float64
throughout, no fastmath; the sums run in point order (numpy's are pairwise).
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from u6d_bench.geometry.jit import njit_cached

_TWO_PI = 2.0 * math.pi


def stack_capacity(max_rounds: int) -> int:
    """Interval-stack size that a depth-first search capped at ``max_rounds`` levels
    never exceeds: 4 roots plus at most one pending sibling per level (+ a margin)."""
    return 4 + int(max_rounds) + 8


@njit_cached(error_model="numpy")
def _eval_fast(al, be, C, theta, second):  # pragma: no cover
    """Mean distance, its derivative and (if ``second``) its 2nd derivative at ``theta``.

    ``d_i^2 = C_i - 2 (alpha_i cos + beta_i sin)``, as ``AxisProblems.eval_fast``.
    """
    n = al.shape[0]
    c = math.cos(theta)
    s = math.sin(theta)
    sg = 0.0
    sgp = 0.0
    sgpp = 0.0
    for i in range(n):
        Pc = al[i] * c + be[i] * s
        dd = C[i] - 2.0 * Pc
        if dd < 0.0:
            dd = 0.0
        hd = al[i] * s - be[i] * c  # (d^2)' / 2
        g = math.sqrt(dd)
        if g > 0.0:
            gp = hd / g
            sg += g
            sgp += gp
            if second:
                sgpp += (Pc - gp * gp) / g  # d'' = ((d^2)''/2 - d'^2) / d
    return sg / n, sgp / n, sgpp / n


@njit_cached(error_model="numpy")
def _eval_precise(Ux, Vk, theta):  # pragma: no cover
    """Value, derivative and 2nd derivative from ``|u - Rot(theta) v|`` (no cancellation)."""
    n = Ux.shape[0]
    c = math.cos(theta)
    s = math.sin(theta)
    sg = 0.0
    sgp = 0.0
    sgpp = 0.0
    for i in range(n):
        u0, u1 = Ux[i, 0], Ux[i, 1]
        w1 = Vk[i, 0] * c - Vk[i, 1] * s
        w2 = Vk[i, 0] * s + Vk[i, 1] * c
        e1 = u0 - w1
        e2 = u1 - w2
        e3 = Ux[i, 2] - Vk[i, 2]
        g = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
        if g > 0.0:
            gp = (u0 * w2 - u1 * w1) / g  # 0.5 (d^2)' / d
            sg += g
            sgp += gp
            sgpp += ((u0 * w1 + u1 * w2) - gp * gp) / g
    return sg / n, sgp / n, sgpp / n


@njit_cached(error_model="numpy")
def _interval_bounds(al, be, C, rho, lip, a, b, work_m, work_d):  # pragma: no cover
    """Lower bounds on [a, b] of f'' and of f (``AxisProblems.interval_bounds``, "mean").

    ``work_m``, ``work_d`` (N,) are scratch: the per-point terms go there first, in a
    branch-free loop that compiles to SIMD (2 square roots and a division per point),
    and are then summed in order.
    """
    n = al.shape[0]
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    for i in range(n):
        ali, bei, rhoi, Ci = al[i], be[i], rho[i], C[i]
        Pa = ali * ca + bei * sa
        Pb = ali * cb + bei * sb
        # rho sin(phi - a) and rho sin(b - phi): both >= 0 iff phi lies in [a, b].
        Sa = bei * ca - ali * sa
        Sb = ali * sb - bei * cb
        P_hi = rhoi if (Sa >= 0.0) & (Sb >= 0.0) else max(Pa, Pb)
        P_lo = -rhoi if (Sa <= 0.0) & (Sb <= 0.0) else min(Pa, Pb)
        work_d[i] = math.sqrt(max(Ci - 2.0 * P_hi, 0.0))  # the point's own minimum
        qmax = max(P_lo * (P_lo - Ci), P_hi * (P_hi - Ci)) + rhoi * rhoi
        s_div = Ci - 2.0 * (P_hi if qmax > 0.0 else P_lo)
        q = -qmax / (s_div * math.sqrt(s_div))  # nan/inf where s_div <= 0: not selected
        work_m[i] = max(q, -lip[i]) if s_div > 0.0 else -lip[i]
    sm = 0.0
    sd = 0.0
    for i in range(n):
        sm += work_m[i]
        sd += work_d[i]
    return sm / n, sd / n


@njit_cached(error_model="numpy")
def _envelope(h, fa, fb, da, db, m):  # pragma: no cover
    """Min over tau in [0, h] of the max of the two minorants, and its argmin (from a).

    Candidates in ``axis._envelope``'s order (ends, crossing, each parabola's vertex);
    the first smallest wins, as ``np.argmin``.
    """
    best = math.inf
    arg = 0.0
    slope = da - db + m * h
    tx = -(fa - fb + db * h - 0.5 * m * h * h) / slope
    tva = -da / m if m > 0.0 else math.nan
    tvb = h - db / m if m > 0.0 else math.nan
    for j in range(5):
        if j == 0:
            t = 0.0
        elif j == 1:
            t = h
        elif j == 2:
            t = tx
        elif j == 3:
            t = tva
        else:
            t = tvb
        if not (math.isfinite(t) and t >= 0.0 and t <= h):
            continue
        qa = fa + da * t + 0.5 * m * t * t
        qb = fb + db * (t - h) + 0.5 * m * (t - h) ** 2
        v = max(qa, qb)
        if v < best:
            best = v
            arg = t
    return best, arg


@njit_cached(error_model="numpy")
def _one_pose(
    bi, pts, A, c, Q, p0, V, rv, tol, near_abs, newton_steps, max_rounds, cap
):  # pragma: no cover
    """The search for pose ``bi`` (see :func:`axis_mean_min`; ``rv`` (K, N) is
    ``|v_perp|``): returns (minimum in metres, intervals left open, stack overflowed).

    A plain function called by the ``prange`` loop: the parallel compiler then has a tiny
    body to transform, which keeps the first (uncached) compile short.
    """
    N = pts.shape[0]
    K = V.shape[0]
    # u_i = Q (A x_i + c - p0) = (Q A) x_i + Q (c - p0).
    M = np.zeros((3, 3))
    w = np.zeros(3)
    for r in range(3):
        for j in range(3):
            w[r] += Q[r, j] * (c[bi, j] - p0[j])
            for q in range(3):
                M[r, j] += Q[r, q] * A[bi, q, j]
    Ux = np.empty((N, 3))
    for i in range(N):
        x0, x1, x2 = pts[i, 0], pts[i, 1], pts[i, 2]
        Ux[i, 0] = M[0, 0] * x0 + M[0, 1] * x1 + M[0, 2] * x2 + w[0]
        Ux[i, 1] = M[1, 0] * x0 + M[1, 1] * x1 + M[1, 2] * x2 + w[1]
        Ux[i, 2] = M[2, 0] * x0 + M[2, 1] * x1 + M[2, 2] * x2 + w[2]
    al = np.empty((K, N))
    be = np.empty((K, N))
    Cc = np.empty((K, N))
    rho = np.empty((K, N))
    lip = np.empty((K, N))
    val = np.empty(K)
    theta = np.empty(K)
    d1 = np.empty(K)
    d2 = np.empty(K)
    cb = np.empty(K)
    lipm = np.empty(K)
    m0 = np.empty(K)
    wm = np.empty(N)  # per-point scratch
    wd = np.empty(N)
    U = math.inf
    for i in range(N):
        wm[i] = math.sqrt(Ux[i, 0] * Ux[i, 0] + Ux[i, 1] * Ux[i, 1])  # |u_perp|
    for k in range(K):
        # Element-wise first (compiles to SIMD), sums after.
        for i in range(N):
            u1, u2, u3 = Ux[i, 0], Ux[i, 1], Ux[i, 2]
            v1, v2, v3 = V[k, i, 0], V[k, i, 1], V[k, i, 2]
            dz = u3 - v3
            al[k, i] = u1 * v1 + u2 * v2
            be[k, i] = u2 * v1 - u1 * v2
            C_ = dz * dz + (u1 * u1 + u2 * u2) + (v1 * v1 + v2 * v2)
            r_ = wm[i] * rv[k, i]  # |u_perp| |v_perp|
            Cc[k, i] = C_
            rho[k, i] = r_
            lip[k, i] = min(wm[i], rv[k, i])  # per-point Lipschitz / concavity modulus
            wd[i] = math.sqrt(max(C_ - 2.0 * r_, 0.0))  # the point's minimum on the circle
        s_al = 0.0
        s_be = 0.0
        s_cb = 0.0
        s_lip = 0.0
        for i in range(N):
            s_al += al[k, i]
            s_be += be[k, i]
            s_lip += lip[k, i]
            s_cb += wd[i]
        cb[k] = s_cb / N  # per-point minima over the whole circle
        lipm[k] = s_lip / N
        m0[k] = -lipm[k]
        # Seed: the minimiser of the mean squared distance (closed form).
        theta[k] = math.atan2(s_be, s_al) % _TWO_PI
        val[k], d1[k], d2[k] = _eval_fast(al[k], be[k], Cc[k], theta[k], True)
        U = min(U, val[k])
    # Safeguarded Newton from the seed, for elements the circle bound cannot drop.
    for k in range(K):
        if not cb[k] < U - tol:
            continue
        for _ in range(newton_steps):
            if d2[k] > 0.0:
                step = -d1[k] / d2[k]
            else:
                step = -0.1 * np.sign(d1[k])
            cand = theta[k] + min(max(step, -0.5), 0.5)
            fc, d1c, d2c = _eval_fast(al[k], be[k], Cc[k], cand, True)
            if not fc < val[k]:
                break  # the same step would be tried again
            theta[k], val[k], d1[k], d2[k] = cand, fc, d1c, d2c
    for k in range(K):
        theta[k] = theta[k] % _TWO_PI
        U = min(U, val[k])
    # Interval stack: ends, values and derivatives there, curvature bound, depth.
    sa = np.empty(cap)
    sb = np.empty(cap)
    sfa = np.empty(cap)
    sfb = np.empty(cap)
    sda = np.empty(cap)
    sdb = np.empty(cap)
    sm = np.empty(cap)
    sdep = np.empty(cap, dtype=np.int64)
    opened = 0
    over = False
    for k in np.argsort(val):  # best seed first: a low shared U prunes the others
        if not cb[k] < U - tol:
            continue
        alk, bek, Ck, rhok, lipk = al[k], be[k], Cc[k], rho[k], lip[k]
        # The Newton point and three more a quarter turn apart start the intervals.
        th0 = theta[k]
        f4 = np.empty(5)
        d4 = np.empty(5)
        f4[0], d4[0] = val[k], d1[k]
        for j in range(1, 4):
            f4[j], d4[j], _ = _eval_fast(alk, bek, Ck, th0 + 0.5 * math.pi * j, False)
        f4[4], d4[4] = f4[0], d4[0]
        sp = 0
        for j in range(3, -1, -1):  # interval 0 on top
            sa[sp] = th0 + 0.5 * math.pi * j
            sb[sp] = th0 + 0.5 * math.pi * (j + 1) if j < 3 else th0 + _TWO_PI
            sfa[sp], sfb[sp] = f4[j], f4[j + 1]
            sda[sp], sdb[sp] = d4[j], d4[j + 1]
            sm[sp] = m0[k]
            sdep[sp] = 0
            sp += 1
        while sp > 0:
            sp -= 1
            a, b = sa[sp], sb[sp]
            fa, fb, da, db = sfa[sp], sfb[sp], sda[sp], sdb[sp]
            m, dep = sm[sp], sdep[sp]
            h = b - a
            # Lipschitz safety net: an interval this narrow cannot hide a lower value.
            if not 0.5 * lipm[k] * h > tol:
                continue
            thr = U - tol
            lb, tc = _envelope(h, fa, fb, da, db, m)
            if not lb < thr:
                continue
            m_t, lb_pp = _interval_bounds(alk, bek, Ck, rhok, lipk, a, b, wm, wd)
            m = max(m, m_t)
            lb, tc = _envelope(h, fa, fb, da, db, m)
            lb = max(lb, lb_pp)
            if not lb < thr:
                continue
            if dep >= max_rounds:
                opened += 1
                continue
            if dep % 3 == 2:
                tc = 0.5 * h
            tc = min(max(tc, 0.01 * h), 0.99 * h)
            s = a + tc
            fs, ds, _ = _eval_fast(alk, bek, Ck, s, False)
            if fs < val[k]:
                val[k] = fs
                theta[k] = s % _TWO_PI
                U = min(U, fs)
            if sp + 2 > cap:
                over = True
                break
            # Children inherit the parent's curvature bound; the side with the lower
            # end value goes on top (found sooner, it prunes more).
            for side in range(2):
                left = (side == 1) == (fa <= fb)
                if left:
                    sa[sp], sb[sp], sfa[sp], sfb[sp] = a, s, fa, fs
                    sda[sp], sdb[sp] = da, ds
                else:
                    sa[sp], sb[sp], sfa[sp], sfb[sp] = s, b, fs, fb
                    sda[sp], sdb[sp] = ds, db
                sm[sp] = m
                sdep[sp] = dep + 1
                sp += 1
        if over:
            break
    # Cancellation-free polish of the elements that may hold the minimum.
    best = math.inf
    for k in range(K):
        v = val[k]
        if v <= U * (1.0 + 1e-6) + near_abs:
            f0, g1, g2 = _eval_precise(Ux, V[k], theta[k])
            step = -g1 / g2 if g2 > 0.0 else 0.0
            step = min(max(step, -1e-3), 1e-3)
            f1, _, _ = _eval_precise(Ux, V[k], theta[k] + step)
            v = f1 if f1 < f0 else f0
        best = min(best, v)
    return best, opened, over


@njit_cached(parallel=True, error_model="numpy")
def axis_mean_min(
    pts, A, c, Q, p0, V, tol, near_abs, newton_steps, max_rounds, cap, out, n_open, overflow
):  # pragma: no cover
    """Exact ``min_k min_theta mean_i |u_i - Rot(theta) v_i^k|`` for each pose (metres).

    Parameters
    ----------
    pts : (N, 3) float64
        Evaluation points, model frame, metres.
    A, c : (B, 3, 3), (B, 3) float64
        Relative poses ``P_g^-1 P_e`` (``relative_pose(R_g, t_g, R_e, t_e)``), metres.
    Q : (3, 3) float64
        ``axis_basis(spec.axis)``: rows ``e1, e2, a``.
    p0 : (3,) float64
        A point of the axis, metres.
    V : (K, N, 3) float64
        ``Q (R_k x_i + t_k - p0)`` for each discrete element k (pose independent).
    tol : float
        Absolute tolerance on the minimum, metres.
    near_abs : float
        Absolute slack (metres) of the "may hold the pose's minimum" test that picks the
        elements to polish (as ``iadd.axis_min``).
    newton_steps, max_rounds : int
        ``axis.NEWTON_STEPS`` and ``axis.MAX_ROUNDS`` (the depth cap of the search).
    cap : int
        Size of the interval stack (:func:`stack_capacity`).
    out : (B,) float64
        Written with the minima, metres.
    n_open : (B,) int64
        Written with the number of intervals left open at the depth cap (0 normally; else
        ``out`` is an upper bound).
    overflow : (B,) bool
        True where the interval stack overflowed (never expected; ``out`` is then not
        exact and the caller recomputes that pose).
    """
    B = A.shape[0]
    N = pts.shape[0]
    K = V.shape[0]
    rv = np.empty((K, N))  # |v_perp|: pose independent
    for k in range(K):
        for i in range(N):
            rv[k, i] = math.sqrt(V[k, i, 0] * V[k, i, 0] + V[k, i, 1] * V[k, i, 1])
    for bi in prange(B):
        out[bi], n_open[bi], overflow[bi] = _one_pose(
            bi, pts, A, c, Q, p0, V, rv, tol, near_abs, newton_steps, max_rounds, cap
        )
