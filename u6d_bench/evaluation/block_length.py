"""The automatic block length of the circular block bootstrap (``--ci-unit block:auto``).

Politis & White (2004), "Automatic block-length selection for the dependent bootstrap",
Econometric Reviews 23(1), with the correction of Patton, Politis & White (2009),
Econometric Reviews 28(4) (the circular bootstrap's constant ``D = 4/3 g(0)^2``): the
length minimising the mean squared error of the bootstrap variance of a mean is

    b = (2 G^2 / D)^(1/3) n^(1/3),   G = sum_k lam(k/M) |k| R(k),
                                     g(0) = sum_k lam(k/M) R(k),  D = 4/3 g(0)^2,

with ``R(k)`` the sample autocovariances of the series, ``lam`` the flat-top (trapezoid)
kernel (1 up to 1/2, then linearly to 0 at 1) and ``M = 2 m`` where ``m`` is the first lag
after which ``K = max(5, log10 n)`` autocorrelations in a row are below ``2 sqrt(log10 n /
n)`` (the correlogram looks negligible); ``b`` is capped at ``min(3 sqrt n, n / 3)``.

With several scenes the correlogram and autocovariances are pooled over them (lags within
a scene), each scene's length scaled by its own ``n^(1/3)``: short scenes (YCB-V's 12 of
~75 frames) would each estimate the dependence poorly (the coverage simulation of
docs/evaluation.md section 8 chose 6 frames per scene at rho 0.9 that way).

The series is what the bootstrap resamples: per frame, the linearised ratio score ``z_t =
v_t - R c_t`` (numerator minus the score times the denominator; its mean's variance is
the ratio's, to first order).
"""

from __future__ import annotations

import math

import numpy as np

#: The correlogram's significance multiplier (Politis & White's c = 2).
C_THRESHOLD = 2.0


def _flat_top(s: np.ndarray) -> np.ndarray:
    """The trapezoid kernel: 1 for |s| <= 1/2, 2 (1 - |s|) up to 1, 0 beyond."""
    a = np.abs(s)
    return np.where(a <= 0.5, 1.0, np.clip(2.0 * (1.0 - a), 0.0, None))


def length_from_autocovariances(acv: np.ndarray, m: int, n: int) -> float:
    """The uncapped circular-bootstrap length ``(2 G^2 / D)^(1/3) n^(1/3)`` (frames).

    Parameters
    ----------
    acv : (>= m + 1,) float
        Autocovariances R(0), R(1), ... (lags 0..m used).
    m : int
        The kernel's bandwidth M (>= 1).
    n : int
        The series' length (frames).

    Returns 0.0 where the long-run variance g(0) is not positive (nothing to estimate).
    """
    k = np.arange(1, m + 1)
    lam = _flat_top(k / m)
    r = np.asarray(acv, np.float64)[1 : m + 1]
    g = 2.0 * float(np.sum(lam * k * r))  # lags -M..M: |k| R(k) is symmetric
    g0 = float(acv[0]) + 2.0 * float(np.sum(lam * r))
    if g0 <= 0.0:
        return 0.0
    d_cb = 4.0 / 3.0 * g0 * g0
    return (2.0 * g * g / d_cb) ** (1.0 / 3.0) * n ** (1.0 / 3.0)


def circular_block_length(x) -> int:
    """Politis-White's block length (with Patton et al.'s circular correction) for one
    series, rounded up, in [1, max(1, ceil(min(3 sqrt n, n / 3)))] frames.

    A constant series, or one of fewer than 4 frames, gets 1: there is no dependence to
    estimate (and no block longer than a third of the series).
    """
    return pooled_block_lengths([x])[0]


def _cap(n: int) -> int:
    """Politis-White's largest block: ceil(min(3 sqrt n, n / 3)), at least 1."""
    return max(1, math.ceil(min(3.0 * math.sqrt(n), n / 3.0))) if n else 1


def pooled_block_lengths(series: list) -> list[int]:
    """One block length per scene from the scenes' series pooled (frames, each >= 1).

    The correlogram and the autocovariances are estimated over every scene at once (lag
    products within a scene only, each scene centred on its own mean, as the bootstrap
    resamples within scenes), so short scenes share one estimate of the dependence; each
    scene's length is then ``(2 G^2 / D)^(1/3) n_s^(1/3)`` with its own ``n_s`` and cap.
    With one scene this is Politis-White on that series. Scenes of fewer than 4 frames,
    and every scene when the pooled series is constant, get 1.
    """
    xs = [np.asarray(x, np.float64).reshape(-1) for x in series]
    sizes = [len(x) for x in xs]
    total = sum(sizes)
    eps = [x - x.mean() for x in xs if len(x)]
    if total < 4 or not eps:
        return [1] * len(xs)
    r0 = sum(float(e @ e) for e in eps) / total
    scale = max(1.0, max(float(np.max(np.abs(x))) for x in xs if len(x)))
    if not r0 > 1e-12 * scale * scale:
        return [1] * len(xs)  # constant (to rounding) within every scene
    kn = max(5, math.ceil(math.log10(total)))
    m_max = max(1, min(max(sizes) - 1, math.ceil(math.sqrt(total)) + kn))
    acv = np.array([sum(float(e[k:] @ e[: len(e) - k]) for e in eps if len(e) > k) / total
                    for k in range(m_max + 1)])
    small = np.abs(acv / r0) < C_THRESHOLD * math.sqrt(math.log10(total) / total)
    m_hat = None
    for m in range(0, m_max - kn + 1):  # the first lag followed by kn negligible ones
        if small[m + 1 : m + 1 + kn].all():
            m_hat = m
            break
    band = m_max if m_hat is None else min(2 * max(m_hat, 1), m_max)
    per_frame = length_from_autocovariances(acv, band, 1)  # times n_s^(1/3) per scene
    return [1 if n < 4 else int(min(_cap(n), max(1, math.ceil(per_frame * n ** (1 / 3)))))
            for n in sizes]


def linearised_series(value: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """Per frame ``v_t - R c_t`` for a ratio score ``R = sum v / sum c`` ((I,) each)."""
    total = float(np.sum(counted))
    ratio = float(np.sum(value)) / total if total > 0 else 0.0
    return np.asarray(value, np.float64) - ratio * np.asarray(counted, np.float64)


def scene_block_lengths(series: np.ndarray, scenes: list[np.ndarray]) -> list[int]:
    """Per scene the largest :func:`pooled_block_lengths` over the columns of ``series``.

    Parameters
    ----------
    series : (I, K) float
        Per image (in (scene, im_id) order) K per-frame series (one per score).
    scenes : list of (n_s,) int
        Each scene's image indices in frame order.
    """
    s = np.asarray(series, np.float64)
    if s.ndim == 1:
        s = s[:, None]
    per_column = [pooled_block_lengths([s[f, j] for f in scenes]) for j in range(s.shape[1])]
    return [max([c[i] for c in per_column] or [1]) for i in range(len(scenes))]
