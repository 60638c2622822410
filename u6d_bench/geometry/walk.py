"""The Delaunay-walk graph of a point set: exact nearest points on degenerate sets too.

A greedy walk on a Delaunay triangulation ends at the exact nearest site of a query:
a site's Voronoi cell is the intersection of the half-spaces of its *facet* neighbours
(the sites whose cells share a 2-face with it), and every facet neighbour is an edge of
every Delaunay triangulation, degenerate (co-spherical) configurations included. So if
the query lies outside the current site's cell it violates one of those half-spaces:
some neighbour is strictly closer, and the walk moves. A site with no closer neighbour
is therefore the nearest (extra edges never change this).

The argument needs the triangulation to be Delaunay, and qhull computes it in floating
point. Two things break that, and this module removes both:

1. **Points closer than qhull can resolve.** Points 1e-16..1e-8 of the extent apart
   (near-duplicates; ``x / 1000`` next to ``x * 0.001``) are either set aside by qhull
   (``Delaunay.coplanar``: they then have no edges) or kept as vertices of sliver
   tetrahedra whose in-sphere tests are noise: both make walks stop at a wrong site.
   Here the distinct sites are split into **layers** that are each *separated*: no
   two sites of one layer are closer than :data:`SEPARATION` times the extent (every
   cluster of sites chained by shorter gaps puts one member into each layer). Each
   layer is tetrahedralised on its own, and a query walks once per layer: the minimum
   over the layers is the minimum over all sites, whatever the partition.
2. **Coordinates far from the origin.** qhull's lifted coordinate ``|x|^2`` loses the
   low digits of an object 50 m from the origin; each layer is centred first (the
   triangulation is translation invariant; the walk itself uses the original sites).

Whatever qhull still sets aside inside a separated layer starts a further layer. Layers
too small (< 5 sites) or flat to tetrahedralise are scanned by brute force when they are
small (:data:`BRUTE_MAX` sites in all); past :data:`MAX_WALKS` walks, or for a set that is
flat as a whole (collinear, coplanar, a single point), there is no graph and ADD-S uses
the KD-tree. Each layer's graph is also checked to contain every site's nearest other
site (a nearest neighbour is always a Delaunay neighbour); a graph that fails is refused,
so a qhull failure costs speed, never exactness.

Nearly co-spherical configurations that qhull merges (lattices) keep a valid
triangulation of each merged cell; what rounding can still change there are edges with
a Voronoi facet of area at rounding level, which moves a squared distance by at most
about 1e-15 of the squared extent (``tests/metrics/test_differential.py`` bounds it on
lattices, jittered lattices and random sets against brute force).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Two sites closer than this fraction of the set's extent go into different layers.
SEPARATION = 1e-6
#: A layer whose thinnest principal extent is below this fraction of its widest is flat.
FLAT_RATIO = 1e-6
#: At most this many walks per query (layers), else the KD-tree answers.
MAX_WALKS = 4
#: Sites of too-small or flat layers scanned by brute force per query, at most.
BRUTE_MAX = 32


@dataclass(frozen=True, eq=False)
class WalkGraph:
    """Separated layers of a point set's distinct sites, each with its Delaunay graph.

    Attributes
    ----------
    sites : (S, 3) float64
        Distinct points in walk-layer order (layer ``w`` is
        ``sites[layer_ptr[w]:layer_ptr[w + 1]]``), metres.
    layer_ptr : (W + 1,) int64
        Layer boundaries in ``sites``; ``W >= 1`` walks per query.
    ptr, nb : (S + 1,) int64, (E,) int32
        CSR adjacency over ``sites`` (edges stay inside a layer).
    nbxyz : (E, 3) float64
        ``sites[nb]``, in adjacency order (contiguous reads in the walk).
    brute : (M, 3) float64
        Distinct points outside every layer, compared with every query (M <= BRUTE_MAX).
    """

    sites: np.ndarray
    layer_ptr: np.ndarray
    ptr: np.ndarray
    nb: np.ndarray
    nbxyz: np.ndarray
    brute: np.ndarray

    @property
    def n_walks(self) -> int:
        return len(self.layer_ptr) - 1

    def starts(self, x: np.ndarray) -> np.ndarray:
        """Per layer, the site nearest ``x`` (3,): where the first walk starts (any is exact)."""
        d = np.einsum("ij,ij->i", self.sites - x, self.sites - x)
        return np.array([lo + int(np.argmin(d[lo:hi]))
                         for lo, hi in zip(self.layer_ptr[:-1], self.layer_ptr[1:])],
                        dtype=np.int64)


def separated_layers(sites: np.ndarray, gap: float) -> list[np.ndarray]:
    """Split distinct sites into layers with no two sites of a layer within ``gap``.

    Sites chained by gaps <= ``gap`` form a cluster; its k-th member (in index order) goes
    to layer k. Two sites of one layer come from different clusters, so they are farther
    apart than ``gap``.

    Returns
    -------
    list of (n_k,) int arrays
        Indices into ``sites``, every site in exactly one layer.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(sites)
    pairs = cKDTree(sites).query_pairs(gap, output_type="ndarray")
    if len(pairs) == 0:
        return [np.arange(n)]
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    order = np.argsort(label, kind="stable")
    first = np.searchsorted(label[order], label[order], side="left")
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n) - first
    return [np.flatnonzero(rank == k) for k in range(int(rank.max()) + 1)]


def _is_flat(p: np.ndarray) -> bool:
    if len(p) < 5:
        return True
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return bool(sv[-1] <= FLAT_RATIO * sv[0])


def _delaunay_edges(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Checked Delaunay edges (src, dst, both directions) of a separated, non-flat layer
    and the indices qhull left out; None when qhull fails or the graph misses a site's
    nearest neighbour."""
    from scipy.spatial import Delaunay, QhullError, cKDTree

    lo, hi = p.min(axis=0), p.max(axis=0)
    try:
        tri = Delaunay(p - (lo + hi) / 2)
    except (QhullError, ValueError):
        return None
    n = len(p)
    indptr, nbrs = tri.vertex_neighbor_vertices
    own = np.repeat(np.arange(n), np.diff(indptr))
    used = np.zeros(n, dtype=bool)
    used[tri.simplices.reshape(-1)] = True
    # Every vertex's nearest other vertex must be one of its neighbours.
    v = np.flatnonzero(used)
    if len(v) < 2:
        return None
    _, nn = cKDTree(p[v]).query(p[v], k=2)
    need = v * n + v[np.asarray(nn)[:, 1]]  # k=2: (len(v), 2) indices
    if not np.isin(need, own * n + nbrs).all():
        return None
    return own, nbrs, np.flatnonzero(~used)


def build_walk_graph(points: np.ndarray) -> WalkGraph | None:
    """The walk graph of a point set (metres), or None where the KD-tree must answer.

    Parameters
    ----------
    points : (N, 3) float
        Model points; duplicates are allowed (they are merged exactly).

    Returns
    -------
    WalkGraph or None
        None for flat, collinear or tiny sets, and where the layers would need more than
        :data:`MAX_WALKS` walks or :data:`BRUTE_MAX` brute-force sites.
    """
    sites = np.unique(np.asarray(points, dtype=np.float64), axis=0)
    if _is_flat(sites):
        return None
    extent = float(np.linalg.norm(np.ptp(sites, axis=0)))
    todo = separated_layers(sites, SEPARATION * extent)
    walks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (site ids, src, dst)
    brute: list[np.ndarray] = []
    while todo:
        ids = todo.pop(0)
        if _is_flat(sites[ids]):
            brute.append(ids)
        else:
            if len(walks) == MAX_WALKS:
                return None
            edges = _delaunay_edges(sites[ids])
            if edges is None:
                return None
            src, dst, left_out = edges
            walks.append((ids, src, dst))
            if len(left_out):  # still separated: a layer of its own
                todo.insert(0, ids[left_out])
        if sum(len(b) for b in brute) > BRUTE_MAX:
            return None
    return _assemble(sites, walks, brute) if walks else None


def _assemble(sites, walks, brute) -> WalkGraph:
    """Concatenate the layers' sites and CSR graphs (only walked sites are kept)."""
    offsets, srcs, dsts, layer_sites = [0], [], [], []
    for ids, src, dst in walks:
        used = np.zeros(len(ids), dtype=bool)
        used[src] = True
        used[dst] = True
        local = np.cumsum(used) - 1  # renumber the walked vertices of this layer
        base = offsets[-1]
        srcs.append(base + local[src])
        dsts.append(base + local[dst])
        layer_sites.append(sites[ids[used]])
        offsets.append(base + int(used.sum()))
    all_sites = np.ascontiguousarray(np.concatenate(layer_sites))
    src = np.concatenate(srcs).astype(np.int64)
    dst = np.concatenate(dsts).astype(np.int64)
    s = len(all_sites)
    edge = np.unique(src * s + dst)
    src, dst = edge // s, edge % s
    ptr = np.zeros(s + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=s), out=ptr[1:])
    nb = dst.astype(np.int32)
    extra = (np.concatenate([sites[b] for b in brute]) if brute else np.zeros((0, 3)))
    return WalkGraph(sites=all_sites, layer_ptr=np.array(offsets, dtype=np.int64), ptr=ptr,
                     nb=nb, nbxyz=np.ascontiguousarray(all_sites[nb]),
                     brute=np.ascontiguousarray(extra, dtype=np.float64))
