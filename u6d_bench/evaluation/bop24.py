"""BOP24 6D detection as ``scripts/eval_bop24_pose.py`` (toolkit commit cea62d6).

The steps are listed in :mod:`u6d_bench.evaluation.bop` (BOP24 part); the target lists,
pairs, errors and matching are that module's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from u6d_bench.evaluation.bop import (
    BOP24_MAX_PER_IMAGE,
    BOP24_MAX_PER_IMAGE_DEFAULT,
    BOP24_VISIB_MIN,
    MSPD_THRESHOLDS,
    MSSD_MM_THRESHOLDS,
    MSSD_THRESHOLDS,
    TOOLKIT_COMMIT,
    Pairs,
    _average_time,
    _codes,
    _pairs,
    _rank_in_group,
    _require_visibility,
    _with_dataset,
    greedy_match,
    normalise,
    pair_errors,
    tables_of,
)
from u6d_bench.evaluation.toolkit_sort import group_lists, nan_groups, toolkit_sorted
from u6d_bench.keys import key_codes


def calc_ap(tp_in_order: np.ndarray, n_gt: int) -> float:
    """score.calc_ap with COCO's 101 recall points, on TP flags in score order."""
    tp = np.cumsum(tp_in_order.astype(bool))
    fp = np.cumsum(~tp_in_order.astype(bool))
    with np.errstate(divide="ignore", invalid="ignore"):
        rec = tp / float(n_gt)
        pre = tp / (tp + fp)
    pre = np.where(np.isfinite(pre), pre, 0.0)
    mrec = np.concatenate(([0], np.sort(rec), [1]))
    # The toolkit sorts rec (not stably) and takes max(mpre[mrec >= rt]): a set maximum,
    # so any order of equal recalls gives the same value.
    mpre = np.concatenate(([0], pre[np.argsort(rec, kind="stable")], [0]))
    rts = np.linspace(0.0, 1.00, 101, endpoint=True)
    suffix = np.maximum.accumulate(mpre[::-1])[::-1]
    # first index with mrec >= rt; mrec is sorted
    idx = np.searchsorted(mrec, rts, side="left")
    vals = np.where(idx < len(mrec), suffix[np.minimum(idx, len(mrec) - 1)], 0.0)
    return float(np.mean(vals))


@dataclass(frozen=True, eq=False)
class Detection:
    """BOP24's threshold-free part.

    Attributes
    ----------
    pairs : Pairs
    est_order : (E',) int
        Evaluated result rows in the toolkit's final order (score, then processing order).
    gt_rows : (G',) int
        BOP-GT rows of the target images.
    est_obj : (E',) int
        The object of each row of ``est_order``.
    processed : (E',) int
        The same rows in the toolkit's processing order (its ``estimates`` list).
    nan_score : (E,) float or None
        The scores, where an evaluated one is NaN: the per-object orders of
        :func:`detection_ap` are then Python's own sorts (:mod:`toolkit_sort`) for the
        objects that hold a NaN score.
    nan_obj : (E,) int or None
        With ``nan_score``: the object of every result row.
    """

    pairs: Pairs
    est_order: np.ndarray
    gt_rows: np.ndarray
    est_obj: np.ndarray
    processed: np.ndarray | None = None
    nan_score: np.ndarray | None = None
    nan_obj: np.ndarray | None = None


def detection(tables, results) -> Detection:
    """Cap per image, target images, evaluated estimates and pairs (steps 1-3)."""
    gt, t24 = tables.gt, tables.targets24
    cap = BOP24_MAX_PER_IMAGE.get(tables.dataset, BOP24_MAX_PER_IMAGE_DEFAULT)
    E = len(results)
    score = np.asarray(results.score, np.float64)
    line = np.asarray(results.line, np.int64)
    eimg = np.stack([results.scene_id, results.im_id], 1).astype(np.int64)
    ekey = np.stack([results.scene_id, results.im_id, results.obj_id], 1).astype(np.int64)
    # 1. cap: per image the `cap` highest scores (file order on ties).
    img_code, = _codes(eimg)
    capped, pos_img = _image_cap(score, line, img_code, cap)
    # 2. target images in file order (first appearance); the toolkit's scene order is the
    #    first appearance of each scene, then of each image within it.
    t_img = np.stack([t24["scene_id"], t24["im_id"]], 1)
    scene_first: dict[int, int] = {}
    im_first: dict[tuple[int, int], int] = {}
    for k, (s, i) in enumerate(t_img.tolist()):
        scene_first.setdefault(s, k)
        im_first.setdefault((s, i), k)
    gt_img = np.stack([gt["scene_id"], gt["im_id"]], 1)
    gt_in = np.array([(s, i) in im_first for s, i in gt_img.tolist()], dtype=bool).reshape(-1)
    gt_rows = np.flatnonzero(gt_in)
    _require_visibility(tables, gt_rows)
    # 3. every object with GT in a target image; its estimates, all of them.
    gt_key = np.stack([gt["scene_id"], gt["im_id"], gt["obj_id"]], 1)
    gk_code, ek_code = _codes(gt_key[gt_rows], ekey)
    has_gt = np.zeros(int(max(gk_code.max(initial=-1), ek_code.max(initial=-1))) + 1, bool)
    has_gt[gk_code] = True
    rows = np.flatnonzero(capped & has_gt[ek_code]) if E else np.zeros(0, np.int64)
    # processing order: scene, image (targets-file order), object (first GT in the image),
    # then score (file order on ties)
    obj_first: dict[tuple[int, int, int], int] = {}
    for r in gt_rows.tolist():
        obj_first.setdefault((int(gt["scene_id"][r]), int(gt["im_id"][r]),
                              int(gt["obj_id"][r])), int(gt["gt_id"][r]))
    s_rank = np.array([scene_first[int(s)] for s in results.scene_id[rows]], np.int64)
    i_rank = np.array([im_first[(int(s), int(i))] for s, i in eimg[rows].tolist()], np.int64)
    o_rank = np.array([obj_first[tuple(k)] for k in ekey[rows].tolist()], np.int64)
    # within each (image, object): score, file order on ties (eval_calc_errors.py's sort)
    _, within = _rank_in_group(ek_code[rows], -score[rows], line[rows], rows)
    nan_img = nan_groups(img_code[rows], score[rows]) if len(rows) else np.zeros(0, np.int64)
    match_lists: list[np.ndarray] = []
    if len(nan_img):
        # images holding a NaN score: every (image, object) list replayed, from the order
        # load_bop_results left it in (eval_calc_errors.py sorts it, match_poses sorts
        # that again)
        in_nan = np.isin(img_code[rows], nan_img)
        a_order = np.lexsort((pos_img[rows], img_code[rows]))
        grp_rows = rows[a_order][in_nan[a_order]]
        at = np.zeros(E, np.int64)
        at[rows] = np.arange(len(rows))
        for lst in group_lists(ek_code[grp_rows], grp_rows,
                               np.unique(ek_code[grp_rows])).values():
            b = toolkit_sorted(lst, score)
            within[at[b]] = np.arange(len(b))
            match_lists.append(toolkit_sorted(b, score))
    proc = np.lexsort((within, o_rank, i_rank, s_rank)) if len(rows) else np.zeros(0, np.int64)
    processed = rows[proc]
    final = processed[np.lexsort((np.arange(len(processed)), -score[processed]))] \
        if len(processed) else processed
    rank_key = np.zeros(E, np.int64)
    rank_key[processed] = np.arange(len(processed))
    for m in match_lists:  # pose_matching.match_poses' order within the group
        rank_key[m] = np.sort(rank_key[m])
    pairs = _pairs(gt_key, ekey, processed, rank_key[processed], gt_rows)
    has_nan = bool(np.isnan(score[processed]).any())
    return Detection(pairs=pairs, est_order=final, gt_rows=gt_rows, est_obj=ekey[final, 2],
                     processed=processed, nan_score=score if has_nan else None,
                     nan_obj=ekey[:, 2] if has_nan else None)


def _image_cap(score: np.ndarray, line: np.ndarray, img_code: np.ndarray,
               cap: int) -> tuple[np.ndarray, np.ndarray]:
    """load_bop_results' cap: (kept, position in the image's sorted list) per row.

    Score descending, file order on ties; in an image holding a NaN score the position
    is Python's own sort of the image's file-order list (:mod:`toolkit_sort`).
    """
    E = len(score)
    _, pos = _rank_in_group(img_code, -score, line, np.arange(E))
    groups = nan_groups(img_code, score)
    if len(groups):
        fo = np.lexsort((np.arange(E), line))
        for lst in group_lists(img_code[fo], fo, groups).values():
            a = toolkit_sorted(lst, score)
            pos[a] = np.arange(len(a))
    return pos < cap, pos


def detection_ap(tables, det: Detection, err_norm: np.ndarray, threshold: float,
                 n_est: int, _sink: list | None = None) -> tuple[dict[int, float], dict[int, int]]:
    """Per object AP and target count at one threshold (calc_pose_detection_scores)."""
    gt = tables.gt
    p = det.pairs
    ok = err_norm < threshold
    gt_est, est_gt = greedy_match(p, ok, err_norm, len(gt["obj_id"]), n_est)
    visible = gt["visib_fract"] >= BOP24_VISIB_MIN
    order = det.est_order
    matched = est_gt[order]
    ignored = (matched >= 0) & ~visible[np.maximum(matched, 0)]
    tp = (matched >= 0) & ~ignored
    aps, counts = {}, {}
    obj_e = gt["obj_id"][det.gt_rows]
    est_obj = det.est_obj
    replay = _nan_objects(det, est_gt, visible)
    # slot -> position in ``order``: the objects of ``replay`` take their replayed order in
    # the slots of their kept estimates (what the bootstrap ranks, per object)
    slots = np.arange(len(order))
    if replay:
        at = np.zeros(n_est, np.int64)
        at[order] = np.arange(len(order))
    for oid in tables.obj_ids:
        n = int((visible[det.gt_rows] & (obj_e == oid)).sum())
        counts[oid] = n
        sel = (est_obj == oid) & ~ignored
        if oid in replay:  # an object holding a NaN score: Python's own sort
            slots[np.flatnonzero(sel)] = at[replay[oid]]
            aps[oid] = calc_ap(est_gt[replay[oid]] >= 0, n) if n > 0 else 0.0
            continue
        aps[oid] = calc_ap(tp[sel], n) if n > 0 else 0.0
    if _sink is not None:  # what the bootstrap needs to redo the APs on resampled images
        _sink.append({"tp": tp, "kept": ~ignored, **({"order": slots} if replay else {})})
    return aps, counts


def _nan_objects(det: Detection, est_gt: np.ndarray, visible: np.ndarray
                 ) -> dict[int, np.ndarray]:
    """Per object holding a NaN score: its scored rows in calc_pose_detection_scores' order.

    That order is ``sorted(obj_ests)`` of the object's estimates in the toolkit's
    ``estimates`` order (:attr:`Detection.processed`) less those matched to a GT under
    ``BOP24_VISIB_MIN`` (which differ per threshold), sorted by Python itself.
    """
    if det.nan_score is None or det.processed is None or det.nan_obj is None:
        return {}
    score, proc = det.nan_score, det.processed
    m = est_gt[proc]
    kept = proc[~((m >= 0) & ~visible[np.maximum(m, 0)])]
    obj = np.asarray(det.nan_obj, np.int64)[kept]
    out = {}
    for oid in np.unique(obj[np.isnan(score[kept])]).tolist():
        out[int(oid)] = toolkit_sorted(kept[obj == oid], score)
    return out


def mean_ap(tables, det: Detection, err_norm: np.ndarray, thresholds, n_est: int,
            _sink: list | None = None) -> dict:
    """eval_bop24_pose.py's mAP of one error: mean over thresholds, then over objects."""
    per_obj: dict[int, list[float]] = {}
    counts: dict[int, int] = {}
    for th in thresholds:
        aps, counts = detection_ap(tables, det, err_norm, float(th), n_est, _sink)
        for oid, ap in aps.items():
            per_obj.setdefault(oid, []).append(ap if counts[oid] > 0 else 0)
    means = {oid: float(np.mean(v)) for oid, v in per_obj.items() if counts[oid] > 0}
    return {"mAP": float(np.mean(list(means.values()))) if means else float("nan"),
            "per_object": {str(k): v for k, v in means.items()},
            "targets_per_object": {str(k): v for k, v in counts.items()},
            "thresholds": list(thresholds)}


def bop24(bundle, results, *, dataset: str | None = None) -> dict:
    """BOP24 as ``scripts/eval_bop24_pose.py``: bop24_mAP_mssd, _mssd_mm, _mspd, bop24_mAP,
    bop25_mAP, bop25_mAP_mm (fractions in [0, 1]), with per-object APs and provenance.

    ``dataset``: the dataset whose rules apply (the estimates kept per image: 200 for
    xyzibd, else 100; default the bundle's)."""
    tables = _with_dataset(tables_of(bundle), dataset)
    det = detection(tables, results)
    n_est = len(results)
    per = {}
    sinks: dict[str, list] = {"mssd": [], "mssd_mm": [], "mspd": []}
    e_mssd = pair_errors(tables, results, det.pairs, "mssd")
    per["mssd"] = mean_ap(tables, det, normalise(tables, det.pairs, "mssd", e_mssd),
                          MSSD_THRESHOLDS, n_est, sinks["mssd"])
    per["mssd_mm"] = mean_ap(tables, det, e_mssd, MSSD_MM_THRESHOLDS, n_est, sinks["mssd_mm"])
    e_mspd = pair_errors(tables, results, det.pairs, "mspd")
    per["mspd"] = mean_ap(tables, det, normalise(tables, det.pairs, "mspd", e_mspd),
                          MSPD_THRESHOLDS, n_est, sinks["mspd"])
    out: dict[str, Any] = {"protocol": "bop24", "script": "scripts/eval_bop24_pose.py",
           "toolkit_commit": TOOLKIT_COMMIT}
    for k in ("mssd", "mssd_mm", "mspd"):
        out[f"bop24_mAP_{k}"] = per[k]["mAP"]
    out["bop24_mAP"] = float(np.mean([per["mssd"]["mAP"], per["mspd"]["mAP"]]))
    out["bop25_mAP"] = float(np.mean([per["mssd"]["mAP"]]))
    out["bop25_mAP_mm"] = float(np.mean([per["mssd_mm"]["mAP"]]))
    cap = BOP24_MAX_PER_IMAGE.get(tables.dataset, BOP24_MAX_PER_IMAGE_DEFAULT)
    out["bop24_average_time_per_image"] = _average_time(results, _capped_order(results, cap))
    out["per_error"] = per
    out["visib_gt_min"] = BOP24_VISIB_MIN
    out["max_estimates_per_image"] = cap
    out["targets"] = tables.sources.get("bop24")
    out["estimates_evaluated"] = int(len(det.est_order))
    # Per detection and GT row what the bootstrap needs (popped by evaluate()).
    gt = tables.gt
    vis = (gt["visib_fract"] >= BOP24_VISIB_MIN)[det.gt_rows]
    out["_per_det"] = {
        "obj_ids": [int(o) for o in tables.obj_ids],
        "est_scene": np.asarray(results.scene_id)[det.est_order],
        "est_im": np.asarray(results.im_id)[det.est_order],
        "est_obj": det.est_obj,
        "gt_scene": np.asarray(gt["scene_id"])[det.gt_rows][vis],
        "gt_im": np.asarray(gt["im_id"])[det.gt_rows][vis],
        "gt_obj": np.asarray(gt["obj_id"])[det.gt_rows][vis],
        "cells": sinks,
    }
    return out


def _capped_order(results, cap: int) -> np.ndarray:
    """load_bop_results' order after its cap: images by first appearance, then score."""
    E = len(results)
    if E == 0:
        return np.zeros(0, np.int64)
    score = np.asarray(results.score, np.float64)
    line = np.asarray(results.line, np.int64)
    img = np.stack([results.scene_id, results.im_id], 1).astype(np.int64)
    (code,), first = key_codes(img, return_index=True)
    img_rank = np.argsort(np.argsort(first, kind="stable"), kind="stable")[code]
    kept, pos = _image_cap(score, line, code, cap)
    order = np.lexsort((pos, img_rank))
    return order[kept[order]]
