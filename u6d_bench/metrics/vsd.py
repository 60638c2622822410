"""Visible Surface Discrepancy (VSD; Hodan et al., ECCV 2018), as BOP19 computes it.

The definition is the BOP toolkit's ``pose_error.vsd`` with
``visibility.estimate_visib_mask_gt/_est`` in ``visib_mode="bop19"``:

1. render the model's depth in the estimated pose and in the GT pose
   (:mod:`u6d_bench.geometry.render`, the toolkit's conventions);
2. turn the test image's depth and both renderings into *distance* images (ray length,
   ``misc.depth_im_to_dist_im_fast``);
3. visibility (tolerance ``delta``): the GT surface is visible where it is rendered and
   not more than ``delta`` behind the test surface, or where the test depth is missing
   (0: counts as visible, BOP19's rule for shiny objects); the estimate's surface where
   the same holds for it, or where it is rendered and the GT surface is visible;
4. over the union ``U`` of the two visibility masks and their intersection ``I``:
   ``e(tau) = (#{p in I : |dist_gt - dist_est| / diameter >= tau} + |U| - |I|) / |U|``
   (the *step* cost), 1 when ``U`` is empty.

BOP19 uses ``tau = 0.05, 0.10, ..., 0.50`` (x diameter), ``delta`` 15 mm (5 mm for
ITODD) and correctness thresholds ``theta = 0.05 .. 0.5`` on ``e``.

Everything here works on arrays (metres): the depth of the test image is an input, read
by the caller. Values equal the toolkit's to floating-point rounding (it compares
float32 depths in millimetres); see ``docs/evaluation.md`` for the renderer tolerance.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.render import (
    PIXEL_OFFSET,
    Window,
    camera_vertices,
    depth_to_distance,
    project_box,
    render_depth_cam,
)

#: BOP19's misalignment tolerances tau (fractions of the object diameter), exactly the
#: toolkit's ``np.arange(0.05, 0.51, 0.05)`` (0.15000000000000002 and so on).
BOP19_TAUS = tuple(np.arange(0.05, 0.51, 0.05).tolist())
#: BOP19's correctness thresholds theta on the VSD error (the same values).
BOP19_THETAS = BOP19_TAUS
#: Visibility tolerance delta (metres) per BOP dataset; 15 mm for any other.
VSD_DELTA_M = {"itodd": 0.005}
DEFAULT_DELTA_M = 0.015


def vsd_delta_m(dataset: str) -> float:
    """BOP19's delta for a dataset name (``itodd``: 5 mm, otherwise 15 mm)."""
    return VSD_DELTA_M.get(str(dataset).lower(), DEFAULT_DELTA_M)


def visibility_masks(dist_test, dist_gt, dist_est, delta_m):
    """BOP19 visibility masks of the GT and estimated surfaces.

    Parameters
    ----------
    dist_test, dist_gt, dist_est : (H, W) float
        Distance images (metres, 0 = none) of the test image and the two renderings.
    delta_m : float
        Visibility tolerance, metres.

    Returns
    -------
    visib_gt, visib_est : (H, W) bool
    """
    missing = dist_test == 0
    visib_gt = ((dist_gt - dist_test <= delta_m) | missing) & (dist_gt > 0)
    rendered_est = dist_est > 0
    visib_est = ((dist_est - dist_test <= delta_m) | missing) & rendered_est
    visib_est |= visib_gt & rendered_est
    return visib_gt, visib_est


def vsd_from_depth(depth_test_m, depth_est_m, depth_gt_m, K, *, diameter_m: float,
                   delta_m: float = DEFAULT_DELTA_M, taus=BOP19_TAUS,
                   window: Window | None = None) -> np.ndarray:
    """VSD errors from the three depth images (the rendering already done).

    Parameters
    ----------
    depth_test_m, depth_est_m, depth_gt_m : (H, W) float
        Camera-z depth, metres, 0 = none: the test image and the model rendered in the
        estimated and GT poses (all the same window of the image).
    K : (3, 3)
        Intrinsics.
    diameter_m : float
        Object diameter (distances are divided by it: tau is a fraction of it).
    delta_m : float
        Visibility tolerance, metres.
    taus : sequence of float
        Misalignment tolerances (fractions of the diameter).
    window : Window, optional
        Where the arrays lie in the image (default: they are the whole image).

    Returns
    -------
    (len(taus),) float64 in [0, 1].
    """
    K = np.asarray(K, dtype=np.float64)
    shapes = {np.shape(depth_test_m), np.shape(depth_est_m), np.shape(depth_gt_m)}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise U6DError(f"VSD needs three depth images of one (H, W) shape, got {shapes}")
    if not (np.isfinite(diameter_m) and diameter_m > 0):
        raise U6DError(f"VSD needs a positive diameter, got {diameter_m}")
    taus = np.asarray(taus, dtype=np.float64).reshape(-1)
    d_test = depth_to_distance(depth_test_m, K, window)
    d_gt = depth_to_distance(depth_gt_m, K, window)
    d_est = depth_to_distance(depth_est_m, K, window)
    visib_gt, visib_est = visibility_masks(d_test, d_gt, d_est, float(delta_m))
    inter = visib_gt & visib_est
    n_union = int(np.count_nonzero(visib_gt | visib_est))
    if n_union == 0:
        return np.ones(len(taus))
    n_comp = n_union - int(np.count_nonzero(inter))
    dists = np.abs(d_gt[inter] - d_est[inter]) / float(diameter_m)
    # Count of dists >= tau for every tau at once (sorted search).
    dists.sort()
    n_over = len(dists) - np.searchsorted(dists, taus, side="left")
    return (n_over + n_comp) / float(n_union)


def vsd(R_e, t_e_m, R_g, t_g_m, depth_test_m, K, vertices_m, faces, *, diameter_m: float,
        delta_m: float = DEFAULT_DELTA_M, taus=BOP19_TAUS, depth_gt_m=None,
        fast: bool | None = None) -> np.ndarray:
    """VSD errors of one estimate against one GT instance (renders both poses).

    Only the image rectangle the two projected models can cover is rendered and
    compared: outside it both renderings are empty, so no pixel there counts.

    Parameters
    ----------
    R_e, t_e_m, R_g, t_g_m : (3, 3), (3,)
        Estimated and GT poses (model -> camera, metres).
    depth_test_m : (H, W) float
        The test image's depth, metres, 0 = missing.
    K : (3, 3)
        Its intrinsics.
    vertices_m, faces : (V, 3) float, (F, 3) int
        The object model (model frame, metres).
    diameter_m, delta_m, taus
        As :func:`vsd_from_depth`.
    depth_gt_m : (H, W) float, optional
        The GT rendering over the whole image, when the caller has it already (several
        estimates of one GT instance).
    fast : bool, optional
        Renderer kernel choice (see :func:`u6d_bench.geometry.render.render_depth`).

    Returns
    -------
    (len(taus),) float64
    """
    depth_test = np.asarray(depth_test_m)
    if depth_test.ndim != 2:
        raise U6DError(f"test depth must be (H, W), got {depth_test.shape}")
    H, W = depth_test.shape
    K = np.asarray(K, dtype=np.float64)
    V = np.asarray(vertices_m, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    V_e = camera_vertices(V, R_e, t_e_m)
    V_g = camera_vertices(V, R_g, t_g_m)
    win = union_window(project_box(V_e, K, W, H, PIXEL_OFFSET),
                       project_box(V_g, K, W, H, PIXEL_OFFSET))
    taus = np.asarray(taus, dtype=np.float64).reshape(-1)
    if win is None:  # neither model reaches the image: the union is empty
        return np.ones(len(taus))
    rows, cols = win.slices
    d_est = render_depth_cam(V_e, F, K, W, H, window=win, fast=fast)
    if depth_gt_m is not None:
        d_gt = np.asarray(depth_gt_m, dtype=np.float64)[rows, cols]
    else:
        d_gt = render_depth_cam(V_g, F, K, W, H, window=win, fast=fast)
    return vsd_from_depth(depth_test[rows, cols], d_est, d_gt, K, diameter_m=diameter_m,
                          delta_m=delta_m, taus=taus, window=win)


def union_window(a: Window | None, b: Window | None) -> Window | None:
    """The smallest window holding both (None when both are None)."""
    if a is None:
        return b
    if b is None:
        return a
    x0, y0 = min(a.x0, b.x0), min(a.y0, b.y0)
    x1 = max(a.x0 + a.width, b.x0 + b.width)
    y1 = max(a.y0 + a.height, b.y0 + b.height)
    return Window(x0, y0, x1 - x0, y1 - y0)


def sphere_projections_overlap(radius_m: float | np.ndarray, t_e_m, t_g_m) -> np.ndarray:
    """The toolkit's shortcut (``misc.overlapping_sphere_projections``): False where the
    projections of the bounding spheres of the two poses surely do not overlap, and VSD
    is 1 without rendering. Vectorised over poses: ``t`` (P, 3) and ``radius_m`` (metres; one,
    or (P,) per pose) -> (P,) bool."""
    te = np.atleast_2d(np.asarray(t_e_m, dtype=np.float64))
    tg = np.atleast_2d(np.asarray(t_g_m, dtype=np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.linalg.norm(te[:, :2] / te[:, 2:] - tg[:, :2] / tg[:, 2:], axis=1)
        thresh = radius_m * (1.0 / te[:, 2] + 1.0 / tg[:, 2])
        return dist < thresh
