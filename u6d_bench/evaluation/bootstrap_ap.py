"""Bootstrap of BOP24's mAPs: COCO's 101-point AP redone on resampled images.

An AP is not a ratio of sums, so it cannot ride on :mod:`bootstrap`'s matrix product.
But resampling images only repeats or drops whole images, and BOP24's matching and its
100-estimates cap are per image, so each detection keeps its TP/FP flag and its place in
the score order: a resample only weights each detection and each GT instance by how often
its image was drawn. The AP under weights ``w`` is then exact:
``TP(k) = sum_{j<=k} w_j tp_j``, ``FP(k) = sum_{j<=k} w_j (1 - tp_j)``, recall
``TP / sum w_gt``, precision ``TP / (TP + FP)``, and COCO's interpolated precision at a
recall point ``r`` is the largest precision among the detections whose recall reaches
``r`` (recall only grows along the order). With weights 1 this is ``bop24.calc_ap``.
"""

from __future__ import annotations

import warnings

import numpy as np

#: COCO's recall points.
RECALL_POINTS = np.linspace(0.0, 1.0, 101)


def weighted_ap(tp: np.ndarray, w_det: np.ndarray, n_gt: np.ndarray) -> np.ndarray:
    """COCO 101-point AP of detections in score order under per-resample weights.

    Parameters
    ----------
    tp : (D,) bool
        TP flag of each detection, in the protocol's order.
    w_det : (B, D) float
        Each detection's weight (its image's draw count) in each resample.
    n_gt : (B,) float
        The weighted number of GT instances.

    Returns
    -------
    (B,) float
        AP in [0, 1]; NaN where ``n_gt`` is 0.
    """
    tp = np.asarray(tp, bool)
    w = np.asarray(w_det, np.float64)
    B, D = w.shape
    out = np.full(B, np.nan)
    ok = n_gt > 0
    if D == 0:
        out[ok] = 0.0
        return out
    ctp = np.cumsum(w * tp, axis=1)
    cfp = np.cumsum(w * ~tp, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rec = ctp / np.asarray(n_gt, np.float64)[:, None]
        pre = np.where(ctp + cfp > 0, ctp / (ctp + cfp), 0.0)
    out[ok] = interpolated_ap(rec, pre, RECALL_POINTS)[ok]
    return out


def interpolated_ap(rec: np.ndarray, pre: np.ndarray, rec_points: np.ndarray) -> np.ndarray:
    """COCO's interpolated AP of each row: the mean over ``rec_points`` of the best
    precision at a recall reaching the point (0 where none does).

    Parameters
    ----------
    rec, pre : (B, D) float
        Recall (non-decreasing along a row, in [0, 1]; non-finite rows give 0) and
        precision after each detection in score order. The precision formula is the
        caller's: COCOeval's and BOP24's differ in the last ulp.
    rec_points : (R,) float
        The recall points, in [0, 1] (COCO: 101 from 0 to 1).

    Returns
    -------
    (B,) float
    """
    B, D = pre.shape
    suffix = np.maximum.accumulate(pre[:, ::-1], axis=1)[:, ::-1]
    # np.searchsorted(rec, points, side="left") row by row, as one flat search: recalls
    # clipped to 1 (>= every point either way) and rows offset by 2 never reach the next
    # row's points
    rows = 2.0 * np.arange(B)[:, None]
    flat = np.clip(np.where(np.isfinite(rec), rec, 0.0), 0.0, 1.0) + rows
    first = np.searchsorted(flat.ravel(), (rec_points[None, :] + rows).ravel(), side="left")
    first = first.reshape(B, -1) - (np.arange(B) * D)[:, None]
    vals = np.where(first < D, np.take_along_axis(suffix, np.minimum(first, D - 1), axis=1),
                    0.0)
    return vals.mean(axis=1)


def _ranked(sel: np.ndarray, order) -> np.ndarray:
    """Positions of one object's detections in its ranking (``order``: slot -> position)."""
    return sel if order is None else np.asarray(order)[sel]


def resampled_maps(det: dict, det_image: np.ndarray, gt_image: np.ndarray,
                   counts: np.ndarray) -> dict[str, np.ndarray]:
    """BOP24's mAPs (percent) under image draw counts.

    Parameters
    ----------
    det : dict
        ``bop24``'s per-detection block: ``obj_ids``, ``est_obj``, ``gt_obj`` and per error
        (``mssd``, ``mssd_mm``, ``mspd``) one ``{"tp", "kept"}`` per threshold (and
        ``order`` where an object holds NaN scores: slot -> position, its ranking).
    det_image, gt_image : (D,), (G,) int
        The resampling's image index of each detection and visible GT instance.
    counts : (B, I) float
        How often each image is drawn in each resample.

    Returns
    -------
    dict
        ``bop24_mAP_mssd``, ``bop24_mAP_mssd_mm``, ``bop24_mAP_mspd``, ``bop24_mAP``,
        ``bop25_mAP``, ``bop25_mAP_mm``: (B,) percent.
    """
    counts = np.asarray(counts, np.float64)
    w_all = counts[:, det_image]  # (B, D)
    est_obj = np.asarray(det["est_obj"])
    gt_obj = np.asarray(det["gt_obj"])
    out = {}
    for error, cells in det["cells"].items():
        per_obj = []
        for oid in det["obj_ids"]:
            n_gt = counts[:, gt_image[gt_obj == oid]].sum(axis=1)
            # "order" (NaN scores): per object, the slots' positions in the toolkit's order
            aps = [weighted_ap(np.asarray(c["tp"])[sel], w_all[:, sel], n_gt)
                   for c in cells
                   for sel in [_ranked(np.flatnonzero((est_obj == oid) & np.asarray(c["kept"])),
                                       c.get("order"))]]
            ap = np.mean(aps, axis=0) if aps else np.full(len(counts), np.nan)
            per_obj.append(np.where(n_gt > 0, ap, np.nan))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a resample without any GT
            out[f"bop24_mAP_{error}"] = 100.0 * np.nanmean(np.array(per_obj), axis=0)
    out["bop24_mAP"] = (out["bop24_mAP_mssd"] + out["bop24_mAP_mspd"]) / 2.0
    out["bop25_mAP"] = out["bop24_mAP_mssd"]
    out["bop25_mAP_mm"] = out["bop24_mAP_mssd_mm"]
    return out
