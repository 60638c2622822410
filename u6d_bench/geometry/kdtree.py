"""Exact nearest-neighbour distances to an object's model points, built once and cached.

ADD-S asks, for every ground-truth point, the distance to its nearest estimated point; in
the model frame that is a nearest-neighbour query against the fixed model points. A test
set issues ~10^8-10^9 such queries against a few dozen models, so the index of each model
is built once (keyed by the points' content) and reused by every call.

Two exact mechanisms answer a query:

1. The KD-tree (pykdtree when installed, else scipy's cKDTree on all cores): :meth:`query`,
   the default of ADD-S.
2. An optional *Voronoi-certified grid* (:meth:`nearest_distance`,
   ``add_s(use_grid=True)``). The model's bounding box (plus a margin) is cut into
   cubes; every cube corner gets its exact nearest model point from the tree. A Voronoi
   cell is convex, so when all 8 corners of a cube share one nearest point ``p`` the whole
   cube lies in ``p``'s closed Voronoi cell: every query inside the cube has ``p`` as an
   exact nearest neighbour. Those queries cost one lookup and one distance, the rest go to
   the tree. It pays only when most queries land within about a point spacing of the
   surface (sub-millimetre pose errors): at realistic noise it settles 5-15 % of them.

3. A *Delaunay walk* (:meth:`mean_nearest_distance`, ADD-S's default when numba is
   installed, see :mod:`u6d_bench.geometry.jit`). The distinct model points are
   tetrahedralised once (qhull). A point ``p`` is the nearest point to a query ``q``
   exactly when no Delaunay neighbour of ``p`` is closer to ``q``, so a walk that moves
   to a closer neighbour until none is closer ends at the exact nearest point. ADD-S's
   queries (a rigidly moved copy of the model, in a spatially coherent order) start each
   walk at the previous query's answer and need ~1.3 moves and ~30 distance evaluations
   each: ~5x faster than the tree. Near-duplicate points, which qhull cannot resolve,
   are split into separate layers walked one after the other, and flat or collinear
   point sets use the tree: see :mod:`u6d_bench.geometry.walk`.

All give the exact Euclidean nearest distance (ties give the same distance); nothing is
approximated. Distances are computed in float64.
"""

from __future__ import annotations

import hashlib
import os
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import stacked_transform
from u6d_bench.geometry.walk import WalkGraph, build_walk_graph

#: Number of model indices kept (LRU); a test set has at most a few dozen objects.
CACHE_SIZE = 128
#: Grid resolution is chosen so that the grid has about this many corners.
GRID_CORNERS = 400_000
#: The grid covers the bounding box grown by this fraction of its diagonal on each side.
GRID_MARGIN = 0.15
#: Tree queries are issued in batches of about this many points (bounded memory).
QUERY_CHUNK = 2_000_000

_CACHE: OrderedDict[str, ModelIndex] = OrderedDict()


def _points_key(points: np.ndarray) -> str:
    h = hashlib.blake2b(digest_size=16)
    h.update(str(points.shape).encode())
    h.update(np.ascontiguousarray(points, dtype=np.float64).tobytes())
    return h.hexdigest()


def _build_tree(points: np.ndarray) -> tuple[Any, str]:
    try:
        from pykdtree.kdtree import KDTree

        return KDTree(points, leafsize=16), "pykdtree"
    except ImportError:  # optional speed-up, see the `fast` extra
        from scipy.spatial import cKDTree

        return cKDTree(points), "scipy"


@dataclass(eq=False)
class ModelIndex:
    """Nearest-neighbour index of one object's model points (metres).

    Use :func:`model_index` to get the cached instance for a points array.
    """

    points: np.ndarray
    #: pykdtree's KDTree or scipy's cKDTree (``backend`` says which; their query keywords
    #: differ, so no common type).
    tree: Any = field(repr=False)
    backend: str = "pykdtree"
    _grid: tuple | None = field(default=None, repr=False)
    _order: np.ndarray | None = field(default=None, repr=False)
    _walk: tuple | None = field(default=None, repr=False)
    #: Queries answered by the certified grid and by the tree so far (diagnostics).
    stats: dict = field(default_factory=lambda: {"grid": 0, "tree": 0})

    # -------------------------------------------------------------- plain tree queries
    def query(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact nearest model point of each query.

        Parameters
        ----------
        queries : (M, 3) float
            Points in the model frame, metres.

        Returns
        -------
        dist : (M,) float
            Euclidean distance to the nearest model point, metres (recomputed in float64).
        index : (M,) int
            Index of that model point.
        """
        q = np.ascontiguousarray(queries, dtype=np.float64)
        if len(q) == 0:
            return np.zeros(0), np.zeros(0, dtype=np.intp)
        if self.backend == "pykdtree":
            _, idx = self.tree.query(q, k=1)
        else:
            _, idx = self.tree.query(q, k=1, workers=-1)
        idx = np.asarray(idx, dtype=np.intp)
        diff = q - self.points[idx]
        return np.sqrt(np.einsum("ij,ij->i", diff, diff)), idx

    # -------------------------------------------------------------- Delaunay walk
    @property
    def walk_graph(self) -> WalkGraph | None:
        """The Delaunay walk's graph (:class:`~u6d_bench.geometry.walk.WalkGraph`), or None.

        None where walks cannot run (flat or collinear points, too many near-duplicate
        layers; see :func:`~u6d_bench.geometry.walk.build_walk_graph`): the tree answers.
        """
        if self._walk is None:
            self._walk = (build_walk_graph(self.points),)
        return self._walk[0]

    def mean_nearest_distance(self, points: np.ndarray, A: np.ndarray, c: np.ndarray,
                              ) -> np.ndarray:
        """Mean over ``points`` of the distance from ``A_b x + c_b`` to the nearest model point.

        This is ADD-S's inner quantity. With numba (see :mod:`u6d_bench.geometry.jit`) it
        runs the compiled Delaunay walk, one pose per task on all cores; otherwise (or for
        flat point sets) chunked tree queries. Both are exact.

        Parameters
        ----------
        points : (N, 3) float
            Points to move (model frame, metres). A spatially coherent order (e.g.
            ``self.points[self.order]``) makes the walks short; any order is exact.
        A : (B, 3, 3) float
        c : (B, 3) float
            Rigid maps into this model's frame (``A`` a rotation, ``c`` metres).

        Returns
        -------
        (B,) float
            Metres.
        """
        from u6d_bench.geometry.jit import KERNEL_LOCK, use_numba

        pts = np.ascontiguousarray(points, dtype=np.float64)
        A = np.ascontiguousarray(A, dtype=np.float64)
        c = np.ascontiguousarray(c, dtype=np.float64)
        out = np.empty(len(A))
        if len(A) == 0:
            return out
        graph = self.walk_graph if use_numba(len(A) * len(pts)) else None
        if graph is not None:
            from u6d_bench.geometry import _walk_numba as kern

            g = graph
            starts = g.starts(pts[0])  # any site is exact; this one is close
            with KERNEL_LOCK:
                if g.n_walks == 1 and len(g.brute) == 0:  # the usual graph
                    kern.mean_nearest_distance_one_layer(g.sites, g.ptr, g.nb, g.nbxyz,
                                                         int(starts[0]), pts, A, c, out)
                else:
                    kern.mean_nearest_distance(g.sites, g.ptr, g.nb, g.nbxyz, starts,
                                               g.brute, pts, A, c, out)
            return out
        step = max(1, QUERY_CHUNK // len(pts))
        for s in range(0, len(A), step):
            # (N, b, 3): each point's queries adjacent, which keeps the tree's caches warm.
            Q = stacked_transform(pts, A[s : s + step], c[s : s + step])
            d = self.query(Q.reshape(-1, 3))[0]
            out[s : s + step] = d.reshape(len(pts), -1).mean(axis=0)
        return out

    # -------------------------------------------------------------- certified grid
    @property
    def grid(self) -> tuple:
        """(origin (3,), cell size, dims (3,), cell labels (cells,), points in grid units)."""
        if self._grid is None:
            self._grid = self._build_grid()
        return self._grid

    def _build_grid(self) -> tuple:
        p = self.points
        lo, hi = p.min(axis=0), p.max(axis=0)
        ext = hi - lo
        diag = float(np.linalg.norm(ext)) or 1e-3
        lo = lo - GRID_MARGIN * diag
        ext = ext + 2 * GRID_MARGIN * diag
        cell = float((np.prod(ext) / GRID_CORNERS) ** (1 / 3))
        # Interior cells plus one border layer on each side labelled "uncertified", so
        # that clipping any outside query into the array lands on an uncertified cell.
        inner = np.maximum(np.ceil(ext / cell).astype(np.int64), 1)
        origin = lo - cell
        dims = inner + 2
        axes = [origin[k] + cell * np.arange(1, inner[k] + 2) for k in range(3)]
        corners = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        _, lab = self.query(corners)
        lab = lab.reshape(tuple(inner + 1))
        c = lab[:-1, :-1, :-1]
        nx, ny, nz = c.shape
        pure = np.ones(c.shape, dtype=bool)
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    pure &= lab[di : di + nx, dj : dj + ny, dk : dk + nz] == c
        labels = np.full(tuple(dims), -1, dtype=np.int32)
        labels[1:-1, 1:-1, 1:-1] = np.where(pure, c, -1)
        pts_grid = (p - origin) / cell
        return origin, cell, dims, labels.reshape(-1), pts_grid

    @property
    def order(self) -> np.ndarray:
        """A spatially coherent (Morton / Z-order) permutation of the model points.

        Querying points in this order keeps successive queries in the same tree branches and
        grid cells; order-independent reductions (means, maxima) can use it freely.
        """
        if self._order is None:
            p = self.points
            span = float(np.ptp(p, axis=0).max()) or 1.0
            g = ((p - p.min(axis=0)) / span * 1023).astype(np.int64)
            code = np.zeros(len(p), dtype=np.int64)
            for bit in range(10):
                for k in range(3):
                    code |= ((g[:, k] >> bit) & 1) << (3 * bit + k)
            self._order = np.argsort(code, kind="stable")
        return self._order

    def certified_fraction(self) -> float:
        """Fraction of grid cells answered without a tree query (diagnostic)."""
        return float((self.grid[3] >= 0).mean())

    def nearest_distance_grid(self, g: np.ndarray) -> np.ndarray:
        """Exact nearest distances for queries given in *grid units* (see :attr:`grid`).

        Parameters
        ----------
        g : (M, 3) float
            ``(q - origin) / cell`` for model-frame queries ``q``; modified in place.

        Returns
        -------
        (M,) float
            Distances in metres.
        """
        origin, cell, dims, labels, pts_grid = self.grid
        ijk = np.floor(g)
        np.clip(ijk, 0, dims - 1, out=ijk)
        strides = np.array([dims[1] * dims[2], dims[2], 1], dtype=np.float64)
        lin = (ijk @ strides).astype(np.intp)
        lab = labels[lin]
        out = np.empty(len(g))
        ok = lab >= 0
        good = np.flatnonzero(ok)
        if len(good):
            diff = g[good] - pts_grid[lab[good]]
            out[good] = np.sqrt(np.einsum("ij,ij->i", diff, diff)) * cell
        bad = np.flatnonzero(~ok)
        self.stats["grid"] += len(good)
        self.stats["tree"] += len(bad)
        if len(bad):
            q = g[bad]
            q *= cell
            q += origin
            out[bad] = self.query(q)[0]
        return out

    def nearest_distance(self, queries: np.ndarray) -> np.ndarray:
        """Exact distance from each model-frame query (M, 3) to the nearest model point."""
        origin, cell = self.grid[0], self.grid[1]
        g = (np.asarray(queries, dtype=np.float64) - origin) / cell
        return self.nearest_distance_grid(g)


def model_index(points: np.ndarray) -> ModelIndex:
    """The cached :class:`ModelIndex` of a points array (built on first use).

    Parameters
    ----------
    points : (N, 3) float
        Model points, metres. The cache key is the array's content, so equal arrays share
        one index however they were created.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise U6DError(
            f"model points must be an (N, 3) array with N >= 1, got shape {p.shape}",
            hint="pass the object's evaluation points in metres.",
        )
    if not np.isfinite(p).all():
        raise U6DError("model points contain NaN or inf", hint="clean the model points.")
    key = _points_key(p)
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    p = np.ascontiguousarray(p).copy()
    p.setflags(write=False)
    tree, backend = _build_tree(p)
    idx = ModelIndex(points=p, tree=tree, backend=backend)
    _CACHE[key] = idx
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return idx


def clear_cache() -> None:
    """Forget every cached model index."""
    _CACHE.clear()


def cpu_workers() -> int:
    """Cores the process may use (what the tree backends parallelise over)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
