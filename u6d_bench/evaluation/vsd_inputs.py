"""VSD errors of (estimate, GT) pairs: the per-tau error table BOP19's AR_VSD is built on.

:func:`vsd_pair_errors` is what the BOP19 evaluation calls. Like the toolkit's
``eval_calc_errors.py`` it gives error 1 (every tau) without rendering where the
bounding-sphere projections of the two poses do not overlap
(``misc.overlapping_sphere_projections``), and otherwise
:func:`u6d_bench.metrics.vsd.vsd`. Work is grouped per image (its depth read once) and
each GT instance is rendered once, whatever its number of estimates.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.render import PIXEL_OFFSET, camera_vertices, project_box, render_depth_cam
from u6d_bench.metrics.vsd import (
    BOP19_TAUS,
    sphere_projections_overlap,
    union_window,
    vsd_delta_m,
    vsd_from_depth,
)


def vsd_pair_errors(
    bundle, results, pair_est: np.ndarray, pair_gt: np.ndarray, source, *,
    taus=BOP19_TAUS, delta_m: float | None = None, fast: bool | None = None,
    progress: Callable[[int], None] | None = None, timings: dict | None = None,
) -> np.ndarray:
    """VSD error of each pair at each tau.

    Parameters
    ----------
    bundle : Bundle
        GT (poses, metres) and images (K, size).
    results : ResultTable
        Estimates (R, t_m).
    pair_est, pair_gt : (P,) int
        Rows of ``results`` and of ``bundle.gt``; each pair's estimate and GT share an image.
    source : DepthSource
        Test depth and meshes (:mod:`u6d_bench.datasets.depth_store`).
    taus : sequence of float
        Misalignment tolerances, fractions of the diameter (BOP19's by default).
    delta_m : float, optional
        Visibility tolerance; default BOP19's for ``source.dataset`` (15 mm; ITODD 5 mm).
    fast : bool, optional
        Renderer kernel: None lets :func:`u6d_bench.geometry.jit.use_numba` choose for the
        whole job's size.

    Returns
    -------
    (P, len(taus)) float64
    """
    from u6d_bench.geometry.jit import use_numba

    taus = np.asarray(taus, dtype=np.float64)
    pair_est = np.asarray(pair_est, dtype=np.int64)
    pair_gt = np.asarray(pair_gt, dtype=np.int64)
    P = len(pair_est)
    out = np.ones((P, len(taus)))
    if P == 0:
        return out
    if delta_m is None:
        delta_m = vsd_delta_m(source.dataset)
    gt = bundle.gt
    diam = np.array([bundle.objects[int(o)].diameter_m for o in gt.obj_id[pair_gt]])
    R_e, t_e = np.asarray(results.R, dtype=np.float64), np.asarray(results.t_m, dtype=np.float64)
    overlap = sphere_projections_overlap(0.5 * diam, t_e[pair_est], gt.t_m[pair_gt])
    todo = np.flatnonzero(overlap)
    if progress is not None and P - len(todo):
        progress(P - len(todo))
    if len(todo) == 0:
        return out
    if fast is None:
        n_faces = sum(len(source.mesh(int(o))[1]) for o in np.unique(gt.obj_id[pair_gt[todo]]))
        fast = use_numba(work=int(len(todo)) * max(n_faces, 1) // 4)
    code = {(int(a), int(b)): i for i, (a, b) in enumerate(
        zip(bundle.images.scene_id.tolist(), bundle.images.im_id.tolist()))}
    img_of = np.array([code[(int(a), int(b))] for a, b in zip(
        gt.scene_id[pair_gt[todo]].tolist(), gt.im_id[pair_gt[todo]].tolist())])
    t_read = t_vsd = 0.0
    order = np.argsort(img_of, kind="stable")
    bounds = np.flatnonzero(np.diff(img_of[order])) + 1
    for group in np.split(order, bounds):
        i_img = int(img_of[group[0]])
        s_id, im_id = int(bundle.images.scene_id[i_img]), int(bundle.images.im_id[i_img])
        K = bundle.images.K[i_img]
        W, H = int(bundle.images.width[i_img]), int(bundle.images.height[i_img])
        t0 = time.perf_counter()
        depth = source.depth_m(s_id, im_id)
        t_read += time.perf_counter() - t0
        t0 = time.perf_counter()
        if depth.shape != (H, W):
            raise U6DError(f"depth of scene {s_id} image {im_id} is {depth.shape[1]}x"
                           f"{depth.shape[0]}, the split says {W}x{H}", path=source.where)
        gt_cache: dict[int, tuple] = {}
        for j in group:
            p = todo[j]
            g, e = int(pair_gt[p]), int(pair_est[p])
            V, F = source.mesh(int(gt.obj_id[g]))
            if g not in gt_cache:
                Vg = camera_vertices(V, gt.R[g], gt.t_m[g])
                box = project_box(Vg, K, W, H, PIXEL_OFFSET)
                d = None if box is None else render_depth_cam(Vg, F, K, W, H, window=box,
                                                              fast=fast)
                gt_cache[g] = (box, d)
            box_g, d_g = gt_cache[g]
            Ve = camera_vertices(V, R_e[e], t_e[e])
            box_e = project_box(Ve, K, W, H, PIXEL_OFFSET)
            win = union_window(box_e, box_g)
            if win is None:
                continue  # neither reaches the image: error 1
            d_e = render_depth_cam(Ve, F, K, W, H, window=win, fast=fast)
            d_gw = np.zeros_like(d_e)
            if box_g is not None:
                r, c = box_g.y0 - win.y0, box_g.x0 - win.x0
                d_gw[r:r + box_g.height, c:c + box_g.width] = d_g
            rows, cols = win.slices
            out[p] = vsd_from_depth(depth[rows, cols], d_e, d_gw, K, diameter_m=float(diam[p]),
                                    delta_m=float(delta_m), taus=taus, window=win)
        t_vsd += time.perf_counter() - t0
        if progress is not None:
            progress(len(group))
    if timings is not None:
        timings["vsd read depth"] = timings.get("vsd read depth", 0.0) + t_read
        timings["vsd render+errors"] = timings.get("vsd render+errors", 0.0) + t_vsd
    return out
