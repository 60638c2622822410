"""Self-normalized confidence intervals over the frames of video-like test sets
(``--ci-unit sn``).

A block bootstrap estimates the variance of a score from blocks of consecutive frames.
With strongly correlated frames and a few hundred of them (LM-O is one sequence of 200),
the blocks are few and the variance they give is biased low, so its intervals
under-cover: 75-80 % for a nominal 95 % at a lag-1 correlation of 0.9, whatever the
block length (docs/evaluation.md, section 8). Self-normalization (Lobato 2001, JASA
96(455); Shao 2010, JASA 105(492)) estimates no variance. With ``theta_t`` the score
computed on the first t frames (frames in order) and ``theta_n`` on all n,

    U = n (theta_n - theta)^2 / D,   D = n^-2 sum_t t^2 (theta_t - theta_n)^2,

converges, for any weakly dependent series and any smooth statistic, to a distribution
free of the dependence (``W(1)^2 / int_0^1 (W(r) - r W(1))^2 dr``; :data:`QUANTILES`,
45.6 at 95 %), so ``theta_n +- sqrt(q D / n)`` is the interval. For a mean, ``t (theta_t -
theta_n)`` is the centred partial sum. No bandwidth or block length is chosen; the
intervals are wider than the bootstrap's, which is what the dependence costs.

The recursive estimates are the scores under 0/1 frame weights (the first t frames), so
they come from the same weighted evaluation as the bootstrap's resamples
(:func:`prefix_weights`): every score gets them, the ratio scores (AUCs, recalls,
BOP19's ARs, VOCap's last strip included) and BOP24's mAPs alike. Frames are taken in
(scene, im_id) order, scenes one after another. Beyond :data:`MAX_PREFIXES` frames the
sum runs over that many evenly spaced prefixes (the table's walks have as many steps).
"""

from __future__ import annotations

import math

import numpy as np

#: Probabilities and quantiles of the limit U, simulated by benchmarks/sn_critical_values.py
#: (400,000 random walks of 2,000 steps, seed 20261225). Lobato (2001) gives 28.31, 45.40
#: and 99.76 at 90, 95 and 99 %.
PROBABILITIES = (
    0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.1, 0.11, 0.12, 0.13, 0.14,
    0.15, 0.16, 0.17, 0.18, 0.19, 0.2, 0.21, 0.22, 0.23, 0.24, 0.25, 0.26, 0.27, 0.28,
    0.29, 0.3, 0.31, 0.32, 0.33, 0.34, 0.35, 0.36, 0.37, 0.38, 0.39, 0.4, 0.41, 0.42,
    0.43, 0.44, 0.45, 0.46, 0.47, 0.48, 0.49, 0.5, 0.51, 0.52, 0.53, 0.54, 0.55, 0.56,
    0.57, 0.58, 0.59, 0.6, 0.61, 0.62, 0.63, 0.64, 0.65, 0.66, 0.67, 0.68, 0.69, 0.7,
    0.71, 0.72, 0.73, 0.74, 0.75, 0.76, 0.77, 0.78, 0.79, 0.8, 0.81, 0.82, 0.83, 0.84,
    0.85, 0.86, 0.87, 0.88, 0.89, 0.9, 0.91, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97, 0.98,
    0.99, 0.995, 0.9975, 0.999,
)
QUANTILES = (
    0.001155, 0.004339, 0.009676, 0.0176, 0.02748, 0.03968, 0.05389, 0.07029, 0.08892,
    0.11, 0.1333, 0.1585, 0.1875, 0.2171, 0.2505, 0.2861, 0.3243, 0.3641, 0.405, 0.4495,
    0.4979, 0.5499, 0.6043, 0.6595, 0.7185, 0.78, 0.847, 0.9143, 0.9885, 1.065, 1.142,
    1.225, 1.31, 1.397, 1.489, 1.589, 1.688, 1.794, 1.903, 2.018, 2.138, 2.259, 2.386,
    2.518, 2.659, 2.803, 2.953, 3.104, 3.263, 3.431, 3.605, 3.79, 3.979, 4.178, 4.388,
    4.61, 4.836, 5.074, 5.325, 5.59, 5.859, 6.148, 6.45, 6.763, 7.089, 7.446, 7.809,
    8.177, 8.583, 9.017, 9.452, 9.922, 10.42, 10.95, 11.52, 12.13, 12.76, 13.42, 14.15,
    14.92, 15.78, 16.72, 17.73, 18.83, 20.02, 21.34, 22.76, 24.45, 26.31, 28.41, 30.79,
    33.57, 36.84, 40.77, 45.64, 52.14, 60.62, 74.03, 100, 130.5, 162.9, 213,
)

#: p-values below the table's last probability are reported as this bound.
MIN_P = 1.0 - 0.999
#: Most prefixes (recursive estimates) evaluated; the critical values' walks have as many
#: steps.
MAX_PREFIXES = 2000
#: Prefixes evaluated at a time (bounds memory to this many x frames weights).
PREFIX_BLOCK = 250


def critical_value(level: float) -> float:
    """The ``level`` quantile of U (e.g. 45.6 at 0.95), interpolated in the table."""
    if not PROBABILITIES[0] <= level <= PROBABILITIES[-1]:
        from u6d_bench.errors import U6DError

        raise U6DError(f"no self-normalized critical value at level {level:g}",
                       hint=f"use a level between {PROBABILITIES[0]:g} and "
                            f"{PROBABILITIES[-1]:g} (default 0.95).")
    return float(np.interp(level, PROBABILITIES, QUANTILES))


def p_value(u: float) -> float:
    """The share of U above ``u``: the two-sided p-value of a difference's statistic
    (at most 1; at least :data:`MIN_P`, the table's end)."""
    cdf = np.interp(u, (0.0, *QUANTILES), (0.0, *PROBABILITIES))
    return float(max(MIN_P, 1.0 - cdf))


def prefix_lengths(n: int, max_prefixes: int = MAX_PREFIXES) -> np.ndarray:
    """The prefix lengths t (frames) whose estimates enter ``D``: 1..n, or
    ``max_prefixes`` evenly spaced ones ending at n."""
    if n <= max_prefixes:
        return np.arange(1, n + 1, dtype=np.int64)
    return np.unique(np.round(np.linspace(1, n, max_prefixes)).astype(np.int64))


def prefix_weights(n: int, lengths: np.ndarray):
    """Yield (b, n) float64 frame weights, 1 on the first t frames, for the lengths t in
    blocks of :data:`PREFIX_BLOCK`."""
    frames = np.arange(n)
    for start in range(0, len(lengths), PREFIX_BLOCK):
        t = np.asarray(lengths[start : start + PREFIX_BLOCK])
        yield (frames[None, :] < t[:, None]).astype(np.float64)


def normaliser(recursive: np.ndarray, lengths: np.ndarray, n: int, estimate: float) -> float:
    """``D = n^-2 sum_t t^2 (theta_t - theta_n)^2`` from the recursive estimates (a sum
    over evenly spaced prefixes scaled by n / their number). A prefix where the score is
    undefined (NaN: nothing counted yet) adds 0."""
    r = np.asarray(recursive, np.float64)
    t = np.asarray(lengths, np.float64)
    d = np.where(np.isfinite(r), t * (r - estimate), 0.0)
    return float(d @ d) / (n * n) * (n / len(t)) if len(t) else 0.0


def half_width(norm: float, n: int, level: float) -> float:
    """Half the width of the interval, ``sqrt(q D / n)`` (the score's units); inf for a
    single frame (no interval)."""
    return math.sqrt(critical_value(level) * norm / n) if n > 1 else math.inf


def statistic(difference: float, norm: float, n: int) -> float:
    """U of a difference (its ``D`` from the difference's recursive estimates): inf where
    ``D`` is 0 but the difference is not, 0 where both are 0."""
    if norm > 0:
        return n * difference * difference / norm
    return 0.0 if difference == 0 else math.inf
