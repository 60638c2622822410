"""Residual of a candidate symmetry: how far the mesh moves off itself.

A probe set ``X`` (surface samples with normals) is moved by each candidate transform and
compared with the dense reference samples: the per-point residual is the point-to-plane
distance to the nearest reference sample (exact for flat patches, independent of the
sampling gap), but never less than the point-to-point distance minus the gap (so a point
that slides off the edge of a face along its plane still counts). In appearance mode a
colour mismatch adds ``tol * colour_distance / colour_tol``. The score of a transform is a
high percentile of these residuals (robust to holes and noise in scans).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from u6d_bench.symmetry.annotate.surface import Surface

#: Point-to-point distances within this many sample gaps are trusted to point-to-plane.
GAP_FACTOR = 1.5
#: Residuals are capped at this many screening tolerances (nothing above matters).
FAR_FACTOR = 1.3


@dataclass(frozen=True, eq=False)
class Verifier:
    """Scores rigid transforms of a surface against itself.

    Parameters
    ----------
    ref : Surface
        Dense reference samples (with a KD-tree).
    probes : Surface
        Probe points moved by the candidates (their first ``n`` are used for quick tests).
    tol : float
        Residual tolerance, metres.
    screen_tol_m : float or None
        Looser threshold for unrefined candidates (axis a few degrees off), metres;
        default ``3 * tol``.
    colour_tol : float or None
        RGB distance (channels in [0, 1]) allowed at ``colour_percentile``; None = geometry
        only.
    percentile : float
        Percentile of the geometric residuals that is the score.
    colour_percentile : float
        Percentile of the colour distances compared with ``colour_tol``. Lower than the
        geometric one: scanned vertex colours carry baked-in shading and small print that
        differ between symmetric views (LM-O's eggbox and glue: p98 0.3-0.5, p90 0.17-0.21),
        while a label that breaks a symmetry moves colour on a large share of the surface.
    workers : int
        Threads for large KD-tree queries.
    """

    ref: Surface
    probes: Surface
    tol: float
    screen_tol_m: float | None = None
    colour_tol: float | None = None
    percentile: float = 98.0
    colour_percentile: float = 90.0
    workers: int = 2

    @property
    def screen_tol(self) -> float:
        return 3.0 * self.tol if self.screen_tol_m is None else self.screen_tol_m

    @property
    def uses_colour(self) -> bool:
        return (
            self.colour_tol is not None
            and self.ref.colours is not None
            and self.probes.colours is not None
        )

    def residuals(self, R: np.ndarray, t: np.ndarray, n: int | None = None):
        """Per-point geometric residuals (K, n) in metres for ``x -> R x + t``, and the
        colour distances (K, n) (None without colour).

        Parameters
        ----------
        R : (K, 3, 3) float
        t : (K, 3) float, metres
        n : int, optional
            Number of probe points (default all).
        """
        R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
        t = np.asarray(t, dtype=np.float64).reshape(-1, 3)
        X = self.probes.points[:n]
        Y = np.einsum("kij,nj->kni", R, X) + t[:, None, :]
        flat = Y.reshape(-1, 3)
        # Far queries are what make KD-trees slow; beyond the bound the residual is "far".
        far_r = FAR_FACTOR * max(self.screen_tol, self.tol)
        bound = far_r + GAP_FACTOR * self.ref.spacing
        w = self.workers if len(flat) > 20_000 else 1  # threads cost more than small queries
        d, idx = self.ref.tree.query(flat, workers=w, distance_upper_bound=bound)
        far = ~np.isfinite(d)
        idx = np.where(far, 0, idx)
        q = self.ref.points[idx]
        p2pl = np.abs(np.einsum("ni,ni->n", flat - q, self.ref.normals[idx]))
        r = np.maximum(p2pl, d - GAP_FACTOR * self.ref.spacing)
        r[far] = far_r
        cd = None
        if self.uses_colour:
            assert self.probes.colours is not None and self.ref.colours is not None
            cp = np.broadcast_to(self.probes.colours[:n][None], Y.shape).reshape(-1, 3)
            cd = np.linalg.norm(cp - self.ref.colours[idx], axis=1)
            cd[far] = 1.0
            cd = cd.reshape(len(R), -1)
        return r.reshape(len(R), -1), cd

    def score(self, R: np.ndarray, t: np.ndarray, n: int | None = None, percentile=None):
        """Robust residual (K,) in metres.

        The ``percentile`` of the geometric residuals; with colour, the larger of that and
        ``tol * colour_distance_at_colour_percentile / colour_tol`` (so ``score < tol``
        means both tests pass).
        """
        q = self.percentile if percentile is None else percentile
        qc = self.colour_percentile - (self.percentile - q)
        res = []
        R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
        t = np.asarray(t, dtype=np.float64).reshape(-1, 3)
        step = max(1, 400_000 // max(1, len(self.probes.points[:n])))
        for s in range(0, len(R), step):
            r, cd = self.residuals(R[s : s + step], t[s : s + step], n)
            sc = np.percentile(r, q, axis=1)
            if cd is not None:
                sc = np.maximum(sc, self.tol * np.percentile(cd, qc, axis=1) / self.colour_tol)
            res.append(sc)
        return np.concatenate(res) if res else np.zeros(0)

    def passes(self, R, t, n: int | None = None) -> np.ndarray:
        """(K,) bool: score below tolerance."""
        return self.score(R, t, n) < self.tol
