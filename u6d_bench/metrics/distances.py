"""Point-distance pose errors: ADD, ADD-S, ACPD and MCPD (metres).

Notation: ``P_e x = R_e x + t_e`` (estimate), ``P_g x = R_g x + t_g`` (ground truth), ``x``
ranging over the object's N evaluation points (model frame, metres). A symmetry
``S = (R_S, t_S)`` acts in the model frame: ``P_g ∘ S`` is an equally correct ground truth.

All functions take batches (``R`` (B,3,3), ``t`` (B,3)) and return (B,) arrays. They work
in chunks of poses, each chunk one BLAS product over all its points, so memory stays
bounded (see :data:`~u6d_bench.metrics._common.CHUNK_PAIRS`) and no Python loop runs over
points or poses.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.jit import KERNEL_LOCK, use_numba
from u6d_bench.geometry.kdtree import model_index
from u6d_bench.metrics._common import check_poses, chunks, relative_pose, stacked_transform
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec


def add(R_e, t_e, R_g, t_g, points) -> np.ndarray:
    """Average distance of model points (Hinterstoisser et al. 2012).

    ``ADD = mean_x || P_e x - P_g x ||``. Lower is better; 0 at the ground truth.

    Parameters
    ----------
    R_e, R_g : (B, 3, 3) float
        Estimated and ground-truth rotations (model -> camera).
    t_e, t_g : (B, 3) float
        Translations, metres.
    points : (N, 3) float
        Evaluation points, model frame, metres.

    Returns
    -------
    (B,) float
        Metres.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import add
    >>> add(R_g, t_g + [0.01, 0.0, 0.0], R_g, t_g, points).round(6)  # 1 cm off
    array([0.01])
    >>> add(half_turn, t_g, R_g, t_g, points).round(4)  # a half turn about z
    array([0.2236])
    """
    R_e, t_e, R_g, t_g, pts = check_poses(R_e, t_e, R_g, t_g, points)
    if use_numba(len(R_e) * len(pts)):
        zero = (np.zeros((1, 3, 3)), np.zeros((1, 3)))
        return _compiled(R_e - R_g, t_e - t_g, *zero, pts, False)
    out = np.empty(len(R_e))
    for s in chunks(len(R_e), len(pts)):
        # Direct difference (no expansion of the square): exact to rounding.
        D = stacked_transform(pts, R_e[s] - R_g[s], t_e[s] - t_g[s])
        out[s] = np.sqrt(np.einsum("nbi,nbi->nb", D, D)).mean(axis=0)
    return out


def add_s(R_e, t_e, R_g, t_g, points, *, use_grid: bool = False) -> np.ndarray:
    """ADD-S: each ground-truth point to its nearest estimated point (YCB-V toolbox, BOP).

    ``ADD-S = mean_x min_y || P_g x - P_e y ||``, computed exactly in the estimate's model
    frame: ``min_y || P_e^-1 P_g x - y ||`` is a nearest-neighbour query against the fixed
    model points, answered by the cached :class:`~u6d_bench.geometry.kdtree.ModelIndex`
    (built once per points array, never per call): a compiled Delaunay walk when numba is
    installed, else KD-tree queries (both exact). The authors' code measures the reverse
    direction (each estimated point to its nearest GT point); the two differ in general.

    Parameters and returns as :func:`add` (metres). Lower is better; 0 at the ground truth.
    ``use_grid=True`` answers queries that fall in a Voronoi-certified grid cell without a
    tree search (exact too, see :mod:`u6d_bench.geometry.kdtree`); it pays only when most
    estimates are within about a point spacing of the truth, so it is off by default.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import add_s
    >>> add_s(half_turn, t_g, R_g, t_g, points).round(6)  # the turn swaps the two points
    array([0.])
    >>> add_s(R_g, t_g + [0.0, 0.0, 0.01], R_g, t_g, points).round(6)
    array([0.01])
    """
    R_e, t_e, R_g, t_g, pts = check_poses(R_e, t_e, R_g, t_g, points)
    index = model_index(pts)
    # Query order: model points in the index's spatial order, all poses of one point
    # adjacent (the mean does not depend on the order; the caches do).
    q_pts = pts[index.order]
    if use_grid:
        out = np.empty(len(R_e))
        for s in chunks(len(R_e), len(pts)):
            A, c = relative_pose(R_e[s], t_e[s], R_g[s], t_g[s])
            g = stacked_transform(q_pts, A, c).reshape(-1, 3)
            g -= index.grid[0]
            g /= index.grid[1]
            out[s] = index.nearest_distance_grid(g).reshape(len(pts), -1).mean(axis=0)
        return out
    A, c = relative_pose(R_e, t_e, R_g, t_g)
    return index.mean_nearest_distance(q_pts, A, c)


def _compiled(A, c, Rs, ts, pts, use_max: bool) -> np.ndarray:
    """The numba kernel of ``min_k reduce_x || (A - R_k) x + (c - t_k) ||``."""
    from u6d_bench.metrics._numba_kernels import min_reduced_distance

    out = np.empty(len(A))
    args = [np.ascontiguousarray(a, dtype=np.float64) for a in (A, c, Rs, ts, pts)]
    with KERNEL_LOCK:
        min_reduced_distance(*args, bool(use_max), out)
    return out


def _elements(spec: SymmetrySpec, continuous_steps, metric: str):
    if spec.case >= SymmetryCase.AXIS and continuous_steps is None:
        raise U6DError(
            f"{metric} needs a finite symmetry set, but this object has a "
            f"{'continuous axis' if spec.case == SymmetryCase.AXIS else 'spherical'} symmetry",
            hint=f"use iadd (exact over the continuous set), or pass continuous_steps=n to "
            f"{metric} for the sampled set (BOP uses 315).",
        )
    if continuous_steps is not None and int(continuous_steps) < 1:
        raise U6DError(f"continuous_steps must be >= 1, got {continuous_steps}")
    return spec.elements(continuous_steps)


def _sym_point_distances(R_e, t_e, R_g, t_g, pts, Rs, ts, reduce: str) -> np.ndarray:
    """min over elements k of reduce_x || P_e x - P_g S_k x ||, for stacks of elements."""
    if use_numba(len(R_e) * len(pts) * len(Rs)):
        # In the ground truth's model frame: || (A - R_k) x + (c - t_k) ||.
        A, c = relative_pose(R_g, t_g, R_e, t_e)
        return _compiled(A, c, Rs, ts, pts, reduce != "mean")
    K = len(Rs)
    out = np.empty(len(R_e))
    for s in chunks(len(R_e), len(pts), per_pair=K):
        # In the ground truth's model frame: || (A - R_k) x + (c - t_k) ||.
        A, c = relative_pose(R_g[s], t_g[s], R_e[s], t_e[s])
        dA = (A[:, None] - Rs[None]).reshape(-1, 3, 3)
        dc = (c[:, None] - ts[None]).reshape(-1, 3)
        D = stacked_transform(pts, dA, dc)
        d = np.sqrt(np.einsum("nbi,nbi->nb", D, D))
        red = d.mean(axis=0) if reduce == "mean" else d.max(axis=0)
        out[s] = red.reshape(-1, K).min(axis=1)
    return out


def acpd(R_e, t_e, R_g, t_g, points, spec: SymmetrySpec, continuous_steps=None) -> np.ndarray:
    """Average closest-pose distance (Hodan et al. 2016) over a finite symmetry set.

    ``ACPD = min_{S in G} mean_x || P_e x - P_g S x ||`` (metres, lower is better).

    Parameters
    ----------
    R_e, t_e, R_g, t_g, points
        As :func:`add`.
    spec : SymmetrySpec
        The object's symmetry. Cases 1-2 use the group itself.
    continuous_steps : int, optional
        Required for cases 3-4 (continuous axis, sphere): sample each continuous axis at
        this many angles (``SymmetrySpec.elements``); otherwise a U6DError is raised,
        because the minimum over a continuous set is :func:`~u6d_bench.metrics.iadd`.

    Returns
    -------
    (B,) float
        Metres.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import acpd
    >>> from u6d_bench.symmetry import SymmetrySpec
    >>> T = np.eye(4)
    >>> T[:3, :3] = half_turn[0]
    >>> c2 = SymmetrySpec.finite([T])  # the half turn about z is a symmetry
    >>> acpd(half_turn, t_g, R_g, t_g, points, c2).round(6)
    array([0.])
    >>> acpd(R_g, t_g + [0.01, 0.0, 0.0], R_g, t_g, points, c2).round(6)
    array([0.01])
    """
    R_e, t_e, R_g, t_g, pts = check_poses(R_e, t_e, R_g, t_g, points)
    Rs, ts = _elements(spec, continuous_steps, "acpd")
    return _sym_point_distances(R_e, t_e, R_g, t_g, pts, Rs, ts, "mean")


def mcpd(R_e, t_e, R_g, t_g, points, spec: SymmetrySpec, continuous_steps=None) -> np.ndarray:
    """Maximum closest-pose distance: ``min_{S in G} max_x || P_e x - P_g S x ||`` (metres).

    Same arguments and rules as :func:`acpd`; this is BOP's MSSD over the same set.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.geometry.transforms import rotation_about_axis
    >>> points = np.array([[0.1, 0.05, 0.05], [-0.1, -0.05, 0.05]])  # model frame, metres
    >>> R_g, t_g = np.eye(3)[None], np.array([[0.0, 0.0, 0.5]])       # ground truth
    >>> half_turn = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.pi)[None]
    >>> from u6d_bench.metrics import mcpd
    >>> from u6d_bench.symmetry import SymmetrySpec
    >>> T = np.eye(4)
    >>> T[:3, :3] = half_turn[0]
    >>> c2 = SymmetrySpec.finite([T])
    >>> mcpd(half_turn, t_g, R_g, t_g, points, c2).round(6)
    array([0.])
    >>> tilt = rotation_about_axis(np.array([1.0, 0.0, 0.0]), 0.1)[None]
    >>> mcpd(tilt, t_g, R_g, t_g, points, c2).round(4)  # the worst point, metres
    array([0.0071])
    """
    R_e, t_e, R_g, t_g, pts = check_poses(R_e, t_e, R_g, t_g, points)
    Rs, ts = _elements(spec, continuous_steps, "mcpd")
    return _sym_point_distances(R_e, t_e, R_g, t_g, pts, Rs, ts, "max")
