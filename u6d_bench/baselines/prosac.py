"""PROSAC (Chum and Matas, CVPR 2005): a rigid pose from ranked 3D-3D matches.

The classical baselines and 3DCor turn their matches (model point, scene point, confidence)
into a pose with :func:`prosac`; each hypothesis is a Kabsch fit
(:func:`u6d_bench.geometry.registration.kabsch`) to three matches. Metres; every random
choice comes from ``seed`` so that a run is deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.registration import kabsch


@dataclass(frozen=True, eq=False)
class ProsacResult:
    """Outcome of :func:`prosac`.

    ``R``, ``t``: best pose (``dst ≈ R src + t``), refitted on its inliers (identity and
    zeros when ``success`` is False); ``inliers`` (N,) bool in the input order;
    ``iterations``: hypotheses drawn; ``success``: a model passed the non-randomness test.
    """

    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    iterations: int
    success: bool

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def _non_random_min(n: np.ndarray, m: int, beta: float, psi: float) -> np.ndarray:
    """I_min(n): the fewest inliers among n that a random model reaches with prob. < psi."""
    from scipy.stats import binom

    # inliers of a wrong model: the m sample points plus Binomial(n - m, beta) by chance
    k = binom.isf(psi, np.maximum(n - m, 0), beta)
    return m + np.nan_to_num(k, nan=0.0).astype(np.int64) + 1


def _distinct_triples(rng: np.random.Generator, n: np.ndarray, with_nth: np.ndarray):
    """(B, 3) sample indices: 3 distinct from range(n_b), or 2 from range(n_b) plus n_b.

    ``n`` (B,) is the range each sample draws from (for ``with_nth`` rows the last index,
    ``n_b``, is added as the third member). Distinctness by skipping: the k-th draw is
    uniform over ``n - k`` values and steps over the ones already taken.
    """
    u = rng.random((len(n), 3))
    i0 = np.floor(u[:, 0] * n).astype(np.int64)
    i1 = np.floor(u[:, 1] * (n - 1)).astype(np.int64)
    i1 += i1 >= i0
    lo, hi = np.minimum(i0, i1), np.maximum(i0, i1)
    i2 = np.floor(u[:, 2] * (n - 2)).astype(np.int64)
    i2 += i2 >= lo
    i2 += i2 >= hi
    i2 = np.where(with_nth, n, i2)
    return np.stack([i0, i1, i2], axis=1)


def prosac(
    src: np.ndarray,
    dst: np.ndarray,
    order: np.ndarray,
    threshold_m: float,
    *,
    max_iters: int = 10000,
    seed: int | np.random.Generator = 0,
    confidence: float = 0.99,
    beta: float = 0.05,
    psi: float = 0.05,
    t_n: int = 200000,
) -> ProsacResult:
    """PROSAC (Chum and Matas, CVPR 2005) for a rigid transform from 3D-3D matches.

    Matches are drawn progressively from the most confident ones (the growth function
    ``T_n`` of the paper), a rigid pose is fitted to each 3-match sample (Kabsch), and the
    matches within ``threshold_m`` of it are its support. Sampling stops when the best
    model is *maximal* (more than ``log(1 - confidence) / log(1 - eps_n^3)`` samples were
    drawn for the stopping length n*, eps_n its inlier ratio among the top n) among the
    lengths n whose support passes the *non-randomness* test (fewer than ``psi`` chance
    that a wrong model, consistent with a random match with probability ``beta``, has as
    many inliers), or after ``max_iters`` samples.

    Parameters
    ----------
    src, dst : (N, 3) float
        Matched points (e.g. model and scene), metres.
    order : (N,) float
        Confidence of each match (higher = better); ties keep the input order.
    threshold_m : float
        Inlier distance ``||R src + t - dst||``.
    max_iters : int
    seed : int or Generator
    confidence : float
        1 - eta_0 of the paper.
    beta, psi : float
        Non-randomness parameters of the paper.
    t_n : int
        T_N of the paper: samples after which PROSAC draws like RANSAC from all N.

    Returns
    -------
    ProsacResult
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    conf = np.asarray(order, dtype=np.float64).reshape(-1)
    N = len(src)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(conf) != N:
        raise U6DError(
            f"prosac needs src, dst of shape (N, 3) and order of shape (N,); got "
            f"{src.shape}, {dst.shape}, {conf.shape}"
        )
    m = 3
    empty = ProsacResult(np.eye(3), np.zeros(3), np.zeros(N, dtype=bool), 0, False)
    if N < m:
        return empty
    rng = np.random.default_rng(seed)
    rank = np.argsort(-conf, kind="stable")  # position -> input index
    s, d = src[rank], dst[rank]
    ns = np.arange(1, N + 1)
    i_min = _non_random_min(ns, m, beta, psi)
    log_eta = math.log(max(1.0 - confidence, 1e-300))
    thr2 = threshold_m * threshold_m

    # growth function: T_n = T_N * prod_{i<m} (n - i) / (N - i), starting at n = m
    n = m
    T_n = float(t_n)
    for i in range(m):
        T_n *= (m - i) / (N - i)
    T_prime = 1.0
    best_count, best_mask = -1, np.zeros(N, dtype=bool)
    best_R, best_t = np.eye(3), np.zeros(3)
    k_max = float(max_iters)
    n_star = N
    t = 0
    batch = 8
    while t < min(k_max, max_iters):
        # The sampling schedule of the next B iterations, then all B hypotheses at once
        # (vectorised); they are then taken in order, exactly as one by one, except that
        # a stopping length n* found inside a batch limits the growth from the next batch.
        B = int(min(batch, max_iters - t))
        batch = min(2 * batch, 512, max(8, 4_000_000 // (3 * N)))  # <= ~100 MB of residuals
        sizes = np.empty(B, dtype=np.int64)
        with_nth = np.empty(B, dtype=bool)
        for b in range(B):
            if t + b + 1 > T_prime and n < n_star:
                n += 1
                T_next = T_n * n / (n - m)
                T_prime += math.ceil(T_next - T_n)
                T_n = T_next
            sizes[b] = n
            with_nth[b] = not (t + b + 1 > T_prime or n >= N)
        sample = _distinct_triples(rng, np.where(with_nth, sizes - 1, sizes), with_nth)
        a, b_ = s[sample], d[sample]  # (B, 3, 3)
        pa = [0, 0, 1]
        pb = [1, 2, 2]
        da = np.linalg.norm(a[:, pa] - a[:, pb], axis=-1)
        db = np.linalg.norm(b_[:, pa] - b_[:, pb], axis=-1)
        # distances must survive a rigid motion: cheap rejection of bad samples
        ok = np.all(np.abs(da - db) <= 2 * threshold_m, axis=1)
        ok &= np.linalg.norm(np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0]), axis=1) >= 1e-12
        idx = np.nonzero(ok)[0]
        counts = np.full(B, -1)
        masks = None
        if len(idx):
            R, tt = kabsch(a[idx], b_[idx])
            res = np.einsum("hij,nj->hni", R, s) + tt[:, None, :] - d[None]
            masks = np.einsum("hni,hni->hn", res, res) < thr2
            counts[idx] = masks.sum(axis=1)
        pos = {int(h): k for k, h in enumerate(idx)}
        stop_at = B
        for h in range(B):
            if t + h >= min(k_max, max_iters):  # the one-by-one loop would not draw it
                stop_at = h
                break
            if counts[h] <= best_count:
                continue
            k = pos[h]
            best_count, best_mask, best_R, best_t = int(counts[h]), masks[k], R[k], tt[k]
            # stopping length n*: among lengths passing non-randomness, fewest samples needed
            i_n = np.cumsum(best_mask)
            passing = i_n >= i_min
            if not passing.any():
                continue
            eps = i_n / ns
            with np.errstate(divide="ignore"):
                denom = np.log1p(-np.minimum(eps**m, 1 - 1e-16))
            k_n = np.where(passing, log_eta / np.where(denom < 0, denom, -1e-300), np.inf)
            best_n = int(np.argmin(k_n))
            n_star, k_max = best_n + 1, float(max(k_n[best_n], 1.0))
        t += stop_at
    if best_count < 0:
        return ProsacResult(np.eye(3), np.zeros(3), np.zeros(N, dtype=bool), t, False)
    success = bool(np.any(np.cumsum(best_mask) >= i_min))
    # local refinement: refit on the inliers until the support stops changing
    R, tt, mask = best_R, best_t, best_mask
    for _ in range(5):
        if mask.sum() < m:
            break
        R2, t2 = kabsch(s[mask], d[mask])
        res = s @ R2.T + t2 - d
        mask2 = np.einsum("ni,ni->n", res, res) < thr2
        if mask2.sum() < mask.sum():
            break
        R, tt, changed = R2, t2, not np.array_equal(mask2, mask)
        mask = mask2
        if not changed:
            break
    inliers = np.zeros(N, dtype=bool)
    inliers[rank] = mask
    if not success:
        return ProsacResult(np.eye(3), np.zeros(3), inliers, t, False)
    return ProsacResult(R, tt, inliers, t, True)
