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
from u6d_bench.geometry.render import (
    PIXEL_OFFSET,
    camera_vertices,
    render_depth_screen,
    screen_box,
    screen_coords,
)
from u6d_bench.metrics.vsd import (
    BOP19_TAUS,
    BOP19_THETAS,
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
    """VSD error of each (estimate, bundle GT) pair at each tau.

    Parameters
    ----------
    bundle : Bundle
        GT (poses, metres), object diameters, images (K).
    results : ResultTable
        Estimates (R, t_m).
    pair_est, pair_gt : (P,) int
        Rows of ``results`` and of ``bundle.gt``; each pair's estimate and GT share an image.
    source : DepthSource
        Test depth and meshes (:mod:`u6d_bench.datasets.depth_store`).
    taus, delta_m, fast, progress, timings
        As :func:`vsd_errors`; ``delta_m`` defaults to BOP19's for ``source.dataset``.

    Returns
    -------
    (P, len(taus)) float64
    """
    gt = bundle.gt
    pair_est = np.asarray(pair_est, dtype=np.int64)
    pair_gt = np.asarray(pair_gt, dtype=np.int64)
    obj = gt.obj_id[pair_gt]
    diam = np.array([bundle.objects[int(o)].diameter_m for o in obj], dtype=np.float64)
    code = {(int(a), int(b)): i for i, (a, b) in enumerate(
        zip(bundle.images.scene_id.tolist(), bundle.images.im_id.tolist()))}
    img = np.array([code[(int(a), int(b))] for a, b in zip(
        gt.scene_id[pair_gt].tolist(), gt.im_id[pair_gt].tolist())], dtype=np.int64)
    return vsd_errors(
        np.asarray(results.R, np.float64)[pair_est], np.asarray(results.t_m, np.float64)[pair_est],
        gt.R[pair_gt], gt.t_m[pair_gt], obj, pair_gt, img,
        bundle.images.scene_id, bundle.images.im_id, bundle.images.K, diam, source,
        widths=bundle.images.width, taus=taus,
        delta_m=vsd_delta_m(source.dataset) if delta_m is None else delta_m, fast=fast,
        progress=progress, timings=timings)


def vsd_errors(
    R_e, t_e_m, R_g, t_g_m, obj_id, gt_key, image, scene_ids, im_ids, K_all, diameter_m,
    source, *, taus=BOP19_TAUS, delta_m: float, fast: bool | None = None,
    progress: Callable[[int], None] | None = None, timings: dict | None = None,
    widths=None,
) -> np.ndarray:
    """VSD errors of pairs given as arrays (the core of :func:`vsd_pair_errors`).

    Parameters
    ----------
    R_e, t_e_m, R_g, t_g_m : (P, 3, 3), (P, 3)
        Estimated and GT poses of each pair (metres).
    obj_id : (P,) int
        Object of each pair (``source.mesh(obj_id)``).
    gt_key : (P,) int
        Identifies the GT instance (pairs with the same key share its rendering).
    image : (P,) int
        Row of the pair's image in ``scene_ids``, ``im_ids``, ``K_all``.
    scene_ids, im_ids : (I,) int;  K_all : (I, 3, 3)
        The images.
    diameter_m : (P,) float
        Object diameter of each pair (tau is a fraction of it; the sphere shortcut uses
        half of it).
    source : DepthSource
    taus : sequence of float
    delta_m : float
        Visibility tolerance, metres.
    fast : bool, optional
        Renderer kernel: None lets :func:`u6d_bench.geometry.jit.use_numba` choose for the
        whole job's size.
    progress : callable(int), optional
        Called with the number of pairs done.
    timings : dict, optional
        Gets "vsd read depth" and "vsd render+errors" (seconds).
    widths : (I,) int, optional
        Image widths the split states: a depth image of another width is an error.

    Returns
    -------
    (P, len(taus)) float64
    """
    from u6d_bench.geometry.jit import use_numba

    taus = np.asarray(taus, dtype=np.float64)
    P = len(obj_id)
    out = np.ones((P, len(taus)))
    if P == 0:
        return out
    diam = np.asarray(diameter_m, dtype=np.float64)
    overlap = sphere_projections_overlap(0.5 * diam, t_e_m, t_g_m)
    todo = np.flatnonzero(overlap)
    if progress is not None and P - len(todo):
        progress(P - len(todo))
    if len(todo) == 0:
        return out
    if fast is None:
        n_faces = sum(len(source.mesh(int(o))[1]) for o in np.unique(obj_id[todo]))
        fast = use_numba(work=int(len(todo)) * max(n_faces, 1) // 4)
    t_read = t_vsd = 0.0
    img_of = np.asarray(image)[todo]
    order = np.argsort(img_of, kind="stable")
    bounds = np.flatnonzero(np.diff(img_of[order])) + 1
    for group in np.split(order, bounds):
        i_img = int(img_of[group[0]])
        s_id, im_id = int(scene_ids[i_img]), int(im_ids[i_img])
        K = np.asarray(K_all[i_img], dtype=np.float64)
        t0 = time.perf_counter()
        depth = source.depth_m(s_id, im_id)
        t_read += time.perf_counter() - t0
        t0 = time.perf_counter()
        H, W = depth.shape
        if widths is not None and int(widths[i_img]) > 0 and int(widths[i_img]) != W:
            raise U6DError(f"depth of scene {s_id} image {im_id} is {W} px wide, the split "
                           f"says {int(widths[i_img])}", path=source.where,
                           hint="read depth from the tree the bundle was built from.")
        gt_cache: dict[int, tuple] = {}
        for j in group:
            p = int(todo[j])
            V, F = source.mesh(int(obj_id[p]))
            g = int(gt_key[p])
            if g not in gt_cache:
                sg = screen_coords(camera_vertices(V, R_g[p], t_g_m[p]), K, PIXEL_OFFSET)
                box = screen_box(*sg, W, H)
                d = None if box is None else render_depth_screen(*sg, F, W, H, window=box,
                                                                 fast=fast)
                gt_cache[g] = (box, d)
            box_g, d_g = gt_cache[g]
            se = screen_coords(camera_vertices(V, R_e[p], t_e_m[p]), K, PIXEL_OFFSET)
            win = union_window(screen_box(*se, W, H), box_g)
            if win is None:
                continue  # neither reaches the image: error 1
            d_e = render_depth_screen(*se, F, W, H, window=win, fast=fast)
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


def bop19_vsd(source, *, fast: bool | None = None, timings: dict | None = None):
    """The ``vsd`` callable of :func:`u6d_bench.evaluation.bop.bop19`: AR_VSD as
    ``eval_bop19_pose.py`` (tau and theta 0.05..0.5, delta by dataset) on the raw BOP
    tables (raw GT rotations, ``models_info.json`` diameters) and the file's estimates as
    written (``R_raw``, ``t_mm``: rotations off orthonormal are rendered as they are)."""

    def run(tables, results, loc) -> dict:
        from u6d_bench.evaluation.bop import average_recall, raw_estimates

        p = loc.pairs
        gt = tables.gt
        g, e = p.pair_gt, p.pair_est
        obj = np.asarray(gt["obj_id"])[g]
        diam = np.array([float(tables.models_info[int(o)]["diameter"]) / 1000.0 for o in obj],
                        dtype=np.float64)
        ims = tables.images
        code = {(int(a), int(b)): i for i, (a, b) in enumerate(
            zip(ims["scene_id"].tolist(), ims["im_id"].tolist()))}
        img = np.array([code[(int(a), int(b))] for a, b in zip(
            gt["scene_id"][g].tolist(), gt["im_id"][g].tolist())], dtype=np.int64)
        delta = vsd_delta_m(tables.dataset or source.dataset)
        # The file's matrices as written (never re-orthonormalised), as the toolkit renders.
        R_file, t_file_mm = raw_estimates(results)
        errs = vsd_errors(
            R_file[e], t_file_mm[e] / 1000.0,
            np.asarray(gt["R"], np.float64)[g], np.asarray(gt["t_mm"], np.float64)[g] / 1000.0,
            obj, g, img, ims["scene_id"], ims["im_id"], ims["K"], diam, source,
            widths=ims.get("width"), taus=BOP19_TAUS, delta_m=delta, fast=fast, timings=timings)
        out = average_recall(loc, errs, BOP19_THETAS)
        out.update({"thresholds": list(BOP19_THETAS), "taus": list(BOP19_TAUS),
                    "delta_m": delta, "depth_from": source.where,
                    "renderer": "u6d_bench.geometry.render (CPU)"})
        return out

    return run
