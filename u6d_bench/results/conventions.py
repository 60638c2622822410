"""Pose conventions people get wrong: transposed rotations and inverted poses.

BOP's result format wants the model-to-camera pose: ``R`` row-major (``r11 r12 r13 r21
...``, the toolkit's ``cam_R_m2c``) and ``t`` the model origin in the camera frame (mm).
Two slips score badly without any row being invalid:

- **transposed** rotations (a column-major writer, or ``R.T`` of a library that stores
  the inverse): every ``R`` is still a rotation, so only the split's GT can tell. Where
  an estimate's ``R^T`` fits its GT instance far better than ``R`` does, for a share of
  the rows, the file is flagged.
- **inverted** poses (the camera in the model frame, ``T_c2m`` instead of ``T_m2c``):
  from the file alone, objects behind the camera (``t_z <= 0``) or centres projecting
  outside every image of their camera; against GT, where the inverse pose
  ``(R^T, -R^T t)`` lands on the GT instance and the pose as written does not.

The findings are warnings (the file is scored as written, never changed); each says the
share of rows and the fix. Thresholds below are deliberately loose: a finding needs a
clear majority of the evidence, so a poor method is not told it has a convention bug.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.records import ResultTable
from u6d_bench.results.problems import WARNING, Problem

#: Flag a convention when at least this share of the rows that can tell shows it.
MIN_SHARE = 0.10
#: ... and at least this many rows.
MIN_ROWS = 3
#: A rotation "fits" GT within this angle (degrees, modulo the object's symmetries) and
#: "does not fit" beyond DONT_FIT_DEG.
FIT_DEG = 15.0
DONT_FIT_DEG = 30.0
#: A centre projecting beyond this fraction of the image size outside it is "outside".
IMAGE_MARGIN = 0.5
#: Symmetry samples per continuous axis for the angle comparison.
_STEPS = 36

KIND_BEHIND = "pose_behind_camera"
KIND_OUTSIDE = "pose_outside_image"
KIND_INVERTED = "pose_inverted"
KIND_TRANSPOSED = "rotation_transposed"

INVERT_FIX = ("if these are camera poses in the model frame (T_c2m), write the inverse: "
              "R' = R^T, t' = -R^T t (BOP's format wants the model-to-camera pose, "
              "cam_R_m2c / cam_t_m2c)")
TRANSPOSE_FIX = ("write R row-major, r11 r12 r13 r21 r22 r23 r31 r32 r33 (BOP's cam_R_m2c "
                 "order; numpy: R.reshape(-1), not R.T.reshape(-1) or order='F')")


def _share(k: int, n: int) -> str:
    return f"{k:,} of {n:,} rows ({100.0 * k / n:.1f} %)"


def _inverse(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Rt = np.transpose(R, (0, 2, 1))
    return Rt, -np.einsum("nij,nj->ni", Rt, t)


def _image_rows(table: ResultTable, bundle) -> np.ndarray:
    """Index into ``bundle.images`` of each row's image (-1: not in the split)."""
    im = bundle.images
    if len(im) == 0:
        return np.full(len(table), -1, np.int64)
    key_im = (im.scene_id.astype(np.int64) << 32) + im.im_id.astype(np.int64)
    order = np.argsort(key_im, kind="stable")
    key = (table.scene_id.astype(np.int64) << 32) + table.im_id.astype(np.int64)
    pos = np.clip(np.searchsorted(key_im[order], key), 0, len(order) - 1)
    hit = key_im[order][pos] == key
    return np.where(hit, order[pos], -1)


def _outside(t_mm: np.ndarray, K: np.ndarray, wh: np.ndarray) -> np.ndarray:
    """Rows whose centre is behind the camera or projects well outside the image."""
    z = t_mm[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.einsum("nij,nj->ni", K, t_mm)[:, :2] / z[:, None]
    lo, hi = -IMAGE_MARGIN * wh, (1.0 + IMAGE_MARGIN) * wh
    inside = (z > 0) & np.all((uv >= lo) & (uv <= hi), axis=1)
    return ~inside


def _sym_angle_deg(R: np.ndarray, R_gt: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Per row, the smallest angle between ``R @ S_k`` and ``R_gt`` over the elements."""
    M = np.einsum("nji,njk->nik", R_gt, R)  # R_gt^T R
    tr = np.einsum("nij,kji->nk", M, S)  # trace(M S_k)
    c = np.clip((tr.max(axis=1) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(c))


def _nearest_gt(table: ResultTable, bundle, t_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the GT instance of its (scene, image, object) nearest to ``t_mm``
    (-1: none) and that distance (mm)."""
    gt = bundle.gt
    n = len(table)
    best = np.full(n, -1, np.int64)
    dist = np.full(n, np.inf)
    if len(gt) == 0 or n == 0:
        return best, dist
    from u6d_bench.keys import key_codes

    est_keys = np.stack([table.scene_id, table.im_id, table.obj_id], 1).astype(np.int64)
    gt_keys = np.stack([gt.scene_id, gt.im_id, gt.obj_id], 1).astype(np.int64)
    ce, cg = key_codes(est_keys, gt_keys)
    order = np.argsort(cg, kind="stable")
    cg_sorted = cg[order]
    lo = np.searchsorted(cg_sorted, ce, "left")
    hi = np.searchsorted(cg_sorted, ce, "right")
    gt_mm = gt.t_m * 1000.0
    # groups are small (instances of one object in one image): loop over the multiplicity
    for j in range(int((hi - lo).max(initial=0))):
        has = lo + j < hi
        rows = np.flatnonzero(has)
        g = order[lo[rows] + j]
        d = np.linalg.norm(t_mm[rows] - gt_mm[g], axis=1)
        better = d < dist[rows]
        best[rows[better]] = g[better]
        dist[rows[better]] = d[better]
    return best, dist


def pose_convention_problems(table: ResultTable | None, bundle=None) -> list[Problem]:
    """Warnings for transposed rotations and inverted poses (never changes the rows).

    Parameters
    ----------
    table : ResultTable or None
        The valid rows of a result file (``R_raw`` / ``t_mm`` as written where present).
    bundle : Bundle, optional
        The split: its cameras for the projection check, its GT for the comparisons.
        Without it only ``t_z <= 0`` is checked.

    Returns
    -------
    list of Problem
        At most one warning per finding (kinds ``pose_behind_camera``,
        ``pose_outside_image``, ``pose_inverted``, ``rotation_transposed``), each naming
        the share of rows, the first line concerned and the fix.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.datasets.examples import toy_bundle
    >>> from u6d_bench.records import ResultTable
    >>> bundle = toy_bundle()  # a cube 0.5 m in front of the camera, in 2 images
    >>> R = np.eye(3)[None].repeat(2, 0)
    >>> t_m = np.array([[0.0, 0.0, -0.5], [0.0, 0.0, -0.5]])  # camera in the model frame
    >>> table = ResultTable(scene_id=np.zeros(2, int), im_id=np.arange(2),
    ...     obj_id=np.ones(2, int), score=np.ones(2), R=R, t_m=t_m,
    ...     time_s=-np.ones(2), line=np.array([2, 3]))
    >>> [p.kind for p in pose_convention_problems(table, bundle)]
    ['pose_behind_camera']
    """
    if table is None or len(table) == 0:
        return []
    n = len(table)
    R = table.R_raw if getattr(table, "R_raw", None) is not None else table.R
    R = np.asarray(R, np.float64).reshape(n, 3, 3)
    t = table.t_mm if getattr(table, "t_mm", None) is not None else table.t_m * 1000.0
    t = np.asarray(t, np.float64).reshape(n, 3)
    line = np.asarray(table.line, np.int64)
    R_inv, t_inv = _inverse(R, t)
    out: list[Problem] = []

    # 1. From the file alone: objects behind the camera.
    behind = t[:, 2] <= 0
    if behind.any():
        k = int(behind.sum())
        inv_front = int((t_inv[behind, 2] > 0).sum())
        msg = (f"{_share(k, n)} put the object behind the camera (t_z <= 0), where no "
               "image can see it")
        fix = "t is the model origin in the camera frame, z forward (mm)"
        if inv_front >= 0.9 * k:
            msg += (f"; their inverse poses (R^T, -R^T t) are in front of it for "
                    f"{inv_front:,} of them")
            fix = INVERT_FIX
        first = int(np.flatnonzero(behind)[0])
        out.append(Problem(int(line[first]), "t", f"t_z = {t[first, 2]:.4g}", msg, fix,
                           WARNING, KIND_BEHIND))
    if bundle is None:
        return out

    # 2. Against the split's cameras: centres projecting outside every image.
    img = _image_rows(table, bundle)
    known = img >= 0
    if known.any():
        rows = np.flatnonzero(known & ~behind)
        K = bundle.images.K[img[rows]]
        wh = np.stack([bundle.images.width[img[rows]], bundle.images.height[img[rows]]], 1)
        outside = _outside(t[rows], K, wh.astype(np.float64))
        k = int(outside.sum())
        if k >= MIN_ROWS and k >= MIN_SHARE * n:
            inv_in = int((~_outside(t_inv[rows[outside]], K[outside],
                                    wh[outside].astype(np.float64))).sum())
            msg = (f"{_share(k, n)} put the object's centre far outside its image "
                   f"(more than {IMAGE_MARGIN:.0%} of the image size beyond the border, "
                   "with the split's intrinsics)")
            fix = ("check that t is in mm in the camera frame and the image ids match the "
                   "split's camera")
            if inv_in >= 0.9 * k:
                msg += f"; inverted, {inv_in:,} of them project inside"
                fix = INVERT_FIX
            first = int(rows[outside][0])
            out.append(Problem(int(line[first]), "t", f"t = {_fmt(t[first])}", msg, fix,
                               WARNING, KIND_OUTSIDE))

    # 3. Against the split's GT: which convention lands on the GT instance?
    if len(bundle.gt) == 0:
        return out
    g, d = _nearest_gt(table, bundle, t)
    g_inv, d_inv = _nearest_gt(table, bundle, t_inv)
    has = (g >= 0) | (g_inv >= 0)
    m = int(has.sum())
    if m == 0:
        return out
    gt_dist = np.linalg.norm(bundle.gt.t_m * 1000.0, axis=1)
    ref = np.where(g >= 0, gt_dist[np.maximum(g, 0)], gt_dist[np.maximum(g_inv, 0)])
    inverted = has & (d_inv < 0.2 * ref) & ~(d < 0.5 * ref)
    k = int(inverted.sum())
    if k >= MIN_ROWS and k >= MIN_SHARE * m:
        first = int(np.flatnonzero(inverted)[0])
        out.append(Problem(
            int(line[first]), "R,t", f"t = {_fmt(t[first])}",
            f"{_share(k, m)} with GT in their image land on it when inverted (R^T, "
            f"-R^T t: median {np.median(d_inv[inverted]):.0f} mm from the GT instance) and "
            f"not as written (median {np.median(d[inverted]):.0f} mm): the poses look "
            "inverted (camera in the model frame)", INVERT_FIX, WARNING, KIND_INVERTED))

    # Transposed: t fits (better than inverted), R^T fits GT and R does not.
    cand = np.flatnonzero((g >= 0) & ~inverted & (d <= d_inv))
    if len(cand) == 0:
        return out
    ang = np.full(len(cand), np.nan)
    ang_t = np.full(len(cand), np.nan)
    obj = table.obj_id[cand]
    for o in np.unique(obj):
        sel = np.flatnonzero(obj == o)
        model = bundle.objects.get(int(o))
        S = model.spec.elements(_STEPS)[0] if model is not None else np.eye(3)[None]
        R_gt = bundle.gt.R[g[cand[sel]]]
        ang[sel] = _sym_angle_deg(R[cand[sel]], R_gt, S)
        ang_t[sel] = _sym_angle_deg(np.transpose(R[cand[sel]], (0, 2, 1)), R_gt, S)
    transposed = (ang_t < FIT_DEG) & (ang > DONT_FIT_DEG)
    k = int(transposed.sum())
    m = len(cand)
    if k >= MIN_ROWS and k >= MIN_SHARE * m:
        rows = cand[transposed]
        fits = int((ang < FIT_DEG).sum())
        out.append(Problem(
            int(line[rows[0]]), "R", "",
            f"{_share(k, m)} with a GT instance near their t fit it with R transposed "
            f"(median rotation error {np.median(ang_t[transposed]):.1f} deg) and not as "
            f"written ({np.median(ang[transposed]):.0f} deg); {fits:,} fit as written: the "
            "rotations look transposed (column-major)", TRANSPOSE_FIX, WARNING,
            KIND_TRANSPOSED))
    return out


def _fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.4g}" for x in np.asarray(v).reshape(-1))


__all__ = ["pose_convention_problems"]
