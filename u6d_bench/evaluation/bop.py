"""The BOP protocols, decision for decision as the BOP toolkit's scripts (commit cea62d6).

``bop19`` (here): ``scripts/eval_bop19_pose.py`` (6D localization, average recall);
``bop24`` (:mod:`u6d_bench.evaluation.bop24`): ``scripts/eval_bop24_pose.py`` (6D
detection, COCO-interpolated mAP), built on the shared steps of this module.

Both read the bundle's raw BOP tables (:mod:`u6d_bench.datasets.bop_tables`): raw GT
rotations, the dataset's own ``models_info.json`` symmetries and diameters, the model
vertices, the target files. Step by step (``docs/evaluation.md``):

BOP19 (visib_gt_min = -1, n_top = -1)
    1. targets: per (scene, image, object) of ``test_targets_bop19.json`` an inst_count;
    2. valid GT: in each image, per target object, the inst_count most visible instances
       (visibility descending, ``scene_gt.json`` order on ties), however little visible;
    3. per target the inst_count estimates of highest score (equal scores: file order);
    4. MSSD / MSPD (vertices, the symmetry set of ``misc.get_symmetry_transformations(info,
       0.01)``) of each kept estimate against every GT instance of its object in the image;
       MSSD is inf where the centres are a diameter or more apart (the toolkit's shortcut);
    5. per threshold (MSSD: 0.05..0.5 x diameter, MSPD: 5..50 px x 640 / width) greedy
       matching in score order, each estimate taking the valid, unmatched GT of smallest
       error below the threshold (lowest gt_id on equal errors);
    6. recall = matched valid GT / valid GT per threshold; AR = np.mean over thresholds.
BOP24 (visib_gt_min = 0.1, n_top = 0)
    1. at most 100 estimates per image (200 for xyzibd), by score;
    2. images of ``test_targets_bop24.json``; every object with GT in the image is a target;
    3. every estimate of such an object, against every GT instance of it;
    4. greedy matching per threshold with every GT matchable; GT under 0.1 visibility are
       not counted and the estimates matched to them are ignored;
    5. per object: precision/recall over the estimates in score order, AP = COCO's 101-point
       interpolation; mean over thresholds, then over objects with a target.

VSD (AR_VSD) plugs in through ``bop19(bundle, results, vsd=fn)``: ``fn(tables, results,
loc)`` computes the VSD errors of ``loc.pairs.pair_est`` x ``loc.pairs.pair_gt`` (rows of
the results and of ``tables.gt``; one column per tau) and returns
``average_recall(loc, errors, thresholds)``; ``bop19_average_recall`` is then the mean of
the three, as the script.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.evaluation.toolkit_sort import group_lists, nan_groups, toolkit_sorted
from u6d_bench.keys import key_codes

#: The toolkit commit these functions were checked against (tests/conformance).
TOOLKIT_COMMIT = "cea62d651c7e395b2e1962b9749e4e89693c6ac4"
#: The scripts' thresholds, as they reach eval_calc_scores.py (np.arange values, exact).
MSSD_THRESHOLDS = tuple(float(x) for x in np.arange(0.05, 0.51, 0.05))
MSPD_THRESHOLDS = tuple(float(x) for x in np.arange(5, 51, 5))
MSSD_MM_THRESHOLDS = tuple(float(x) for x in range(2, 21, 2))
MAX_SYM_DISC_STEP = 0.01
#: MSSD searches the convex hull's vertices only (where a maximum of a distance is) when
#: a call has at least this much work (pairs x symmetry elements x vertices); below it,
#: every vertex costs less than the hull (Qhull, and scipy.spatial's import: ~0.1 s per
#: model, ~0.5 s once). Either way the maximum is the brute force's.
HULL_MIN_WORK = 20_000_000
BOP24_VISIB_MIN = 0.1
BOP24_MAX_PER_IMAGE = {"xyzibd": 200}
BOP24_MAX_PER_IMAGE_DEFAULT = 100


def dataset_from_result_name(path) -> str | None:
    """The dataset of a result file named the BOP way, as ``inout.parse_result_filename``.

    ``METHOD_DATASET-SPLIT[-TYPE][_ID].csv``: the part after the first ``_``, up to its
    first ``-``; None where the name is not of that form (the toolkit refuses such a name).
    """
    from pathlib import Path

    stem = Path(str(path)).name.split(".")[0]
    parts = stem.split("_")
    if len(parts) < 2 or "-" not in parts[1] or not parts[1].split("-")[0]:
        return None
    return parts[1].split("-")[0]


def dataset_rules(bundle, result_path=None) -> dict:
    """Which dataset's rules (VSD delta, BOP24's estimates per image) the protocols apply.

    The toolkit takes them from the result file's name (``METHOD_DATASET-SPLIT``); so do
    the BOP modes when the file is named that way, else from the bundle's dataset.

    Returns
    -------
    dict
        ``dataset`` (the name used), ``from`` ("result file name" or "bundle"),
        ``bundle_dataset``.
    """
    own = getattr(getattr(bundle, "bop", None), "dataset", None) or ""
    named = None if result_path is None else dataset_from_result_name(result_path)
    if named:
        return {"dataset": named, "from": "result file name", "bundle_dataset": own}
    return {"dataset": own, "from": "bundle", "bundle_dataset": own}


def _with_dataset(tables, dataset: str | None):
    """``tables`` under another dataset name (the rules keyed on it)."""
    import dataclasses

    if not dataset or dataset == tables.dataset:
        return tables
    return dataclasses.replace(tables, dataset=dataset)


def protocols(bundle, results, *, bop19: bool = False, bop24: bool = False,
              timings: dict | None = None, vsd=None, dataset: str | None = None) -> dict:
    """``{"bop19": ..., "bop24": ...}`` for the protocols asked (scores.json entries).

    ``vsd``: passed to :func:`bop19` (AR_VSD; :func:`u6d_bench.evaluation.vsd_inputs.bop19_vsd`).
    ``dataset``: the dataset whose rules apply (:func:`dataset_rules`; default the
    bundle's).
    """
    import time

    from u6d_bench.evaluation.bop24 import bop24 as run_bop24

    run_bop19 = globals()["bop19"]  # the function: the flag of that name hides it here
    out = {}
    for name, on in (("bop19", bop19), ("bop24", bop24)):
        if on:
            t0 = time.perf_counter()
            out[name] = (run_bop19(bundle, results, vsd=vsd, dataset=dataset)
                         if name == "bop19" else run_bop24(bundle, results, dataset=dataset))
            if timings is not None:
                timings[name] = time.perf_counter() - t0
    return out


def protocol_scores(bundle, results, *, bop19: bool = False, bop24: bool = False,
                    vsd: bool | None = None, data_root=None,
                    timings: dict | None = None, rules: dict | None = None
                    ) -> tuple[dict, dict]:
    """The scores.json entries of the protocols asked, and what the bootstrap resamples.

    Parameters
    ----------
    vsd, data_root
        As for :func:`u6d_bench.evaluation.evaluate` (see :func:`vsd_step`).

    Returns
    -------
    entries : dict
        ``{"bop19": ..., "bop24": ...}`` for the protocols asked.
    per_gt : dict
        ``"bop19"``: per GT instance (validity, hits per error); ``"bop24"``: per
        detection; both taken out of the entries.
    rules : dict, optional
        :func:`dataset_rules` (default: the bundle's dataset); recorded in each entry
        as ``dataset_rules``.
    """
    timings = {} if timings is None else timings
    vsd_fn = vsd_step(bundle, vsd, data_root, timings) if bop19 else None
    rules = dataset_rules(bundle) if rules is None else rules
    entries = protocols(bundle, results, bop19=bop19, bop24=bop24, timings=timings, vsd=vsd_fn,
                        dataset=rules.get("dataset"))
    for entry in entries.values():
        entry["dataset_rules"] = dict(rules)
    per_gt = {}
    if "bop19" in entries:
        per_gt["bop19"] = entries["bop19"].pop("_per_gt")
    if "bop24" in entries:
        per_gt["bop24"] = entries["bop24"].pop("_per_det")
    return entries, per_gt


def vsd_step(bundle, vsd: bool | None, data_root, timings: dict):
    """BOP19's VSD step, or None when it is skipped.

    ``vsd`` True: required (a U6DError naming the fixes when there is no depth); False:
    skipped; None: computed when depth is there (the bundle's ``vsd/`` members or
    ``data_root``, a BOP tree).
    """
    if vsd is False:
        return None
    from u6d_bench.datasets.depth_store import INDEX, open_depth
    from u6d_bench.evaluation.vsd_inputs import bop19_vsd

    has = data_root is not None or INDEX in (bundle.manifest.get("members") or {})
    if not has and vsd is None:
        return None
    return bop19_vsd(open_depth(bundle, data_root), timings=timings)


def tables_of(bundle):
    """The bundle's raw BOP tables, or a U6DError saying how to rebuild it."""
    t = getattr(bundle, "bop", None)
    if t is None:
        m = getattr(bundle, "manifest", {}) or {}
        cmd = m.get("command") or "u6d-bench build bop ROOT -o BUNDLE.u6d"
        version = m.get("format_version")
        if m.get("source") not in ("bop", "synthetic"):
            why = f"it was not built from a BOP tree (source {m.get('source')!r})"
        elif isinstance(version, int) and version < 2:
            why = f"it was built by an older u6d-bench (bundle format {version})"
        else:
            why = "it was written without them"
            if str(m.get("bop_tables", "")).startswith("not stored"):
                why += f" ({m['bop_tables']})"
        raise U6DError(
            f"the BOP modes need the raw BOP tables (raw GT rotations, visibilities, targets, "
            f"models_info.json, model vertices) and this bundle has none: {why}",
            path=getattr(bundle, "path", None),
            hint=f"rebuild it from the BOP tree with the current u6d-bench: {cmd}",
        )
    return t


# ---------------------------------------------------------------------- shared steps
def _codes(keys: np.ndarray, *others: np.ndarray):
    """Compact codes of integer key rows, shared across several arrays of rows."""
    return key_codes(keys, *others)


def _rank_in_group(group: np.ndarray, *sort_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Order (by group, then the keys, last key least significant) and the rank in group."""
    order = np.lexsort(tuple(reversed(sort_keys)) + (group,)) if len(group) else np.zeros(0, int)
    g = group[order]
    first = np.searchsorted(g, g, side="left")
    rank = np.empty(len(group), np.int64)
    rank[order] = np.arange(len(group)) - first
    return order, rank


@dataclass(frozen=True, eq=False)
class Pairs:
    """Estimates kept for a protocol and their (estimate, GT) pairs.

    Attributes
    ----------
    est : (E,) int
        Result rows evaluated, in the toolkit's processing order.
    pair_est, pair_gt : (P,) int
        Result row and BOP-GT row of each pair, grouped by (image, object), estimates in
        decreasing score (file order on ties), GT in scene_gt.json order.
    pair_group : (P,) int
        Group code of each pair.
    group_n_gt : (M,) int
        GT instances per group code.
    """

    est: np.ndarray
    pair_est: np.ndarray
    pair_gt: np.ndarray
    pair_group: np.ndarray
    group_n_gt: np.ndarray


def _pairs(gt_keys, est_keys, est_rows, est_rank_key, gt_rows):
    """Every (kept estimate, GT of its group) pair; ``est_rank_key`` orders estimates."""
    g_gt, g_est = _codes(gt_keys[gt_rows], est_keys[est_rows])
    order = np.lexsort((est_rank_key, g_est)) if len(est_rows) else np.zeros(0, int)
    est_sorted, ge = est_rows[order], g_est[order]
    gt_order = np.argsort(g_gt, kind="stable")
    M = int(max(g_gt.max(initial=-1), g_est.max(initial=-1))) + 1
    size = np.bincount(g_gt, minlength=M)
    start = np.searchsorted(g_gt[gt_order], np.arange(M), side="left")
    reps = size[ge]
    pe = np.repeat(est_sorted, reps)
    pg_code = np.repeat(ge, reps)
    offs = np.arange(len(pe)) - np.repeat(np.cumsum(reps) - reps, reps)
    pg = gt_rows[gt_order[start[pg_code] + offs]] if len(pe) else pe
    return Pairs(est=est_sorted, pair_est=pe, pair_gt=pg, pair_group=pg_code, group_n_gt=size)


def greedy_match(pairs: Pairs, ok: np.ndarray, err: np.ndarray, n_gt: int,
                 n_est: int) -> tuple[np.ndarray, np.ndarray]:
    """pose_matching.match_poses on every group at once.

    Estimates in score order each take, among the GT of their group they may match
    (``ok``: valid, error below the threshold) and that are still free, the one of
    smallest error (the first in GT order on equal errors).

    Returns
    -------
    gt_est : (n_gt,) int
        The matched result row per GT row, -1 where none.
    est_gt : (n_est,) int
        The matched GT row per result row, -1 where none.
    """
    gt_est = np.full(n_gt, -1, np.int64)
    est_gt = np.full(n_est, -1, np.int64)
    P = len(pairs.pair_est)
    if P == 0:
        return gt_est, est_gt
    grp = pairs.pair_group
    # Groups with one GT instance (nearly all): the first estimate that may match it wins.
    single = pairs.group_n_gt[grp] == 1
    cand = np.flatnonzero(single & ok)
    if len(cand):
        _, first = np.unique(grp[cand], return_index=True)
        win = cand[first]
        gt_est[pairs.pair_gt[win]] = pairs.pair_est[win]
        est_gt[pairs.pair_est[win]] = pairs.pair_gt[win]
    multi = np.flatnonzero(~single & ok)
    if len(multi):
        # pairs of a group are contiguous: walk the groups that have a possible match
        starts = np.flatnonzero(np.r_[True, grp[1:] != grp[:-1]])
        ends = np.r_[starts[1:], P]
        which = np.unique(np.searchsorted(starts, multi, side="right") - 1)
        for a, z in zip(starts[which].tolist(), ends[which].tolist()):
            idx = np.arange(a, z)
            taken: set[int] = set()
            ests = pairs.pair_est[idx]
            runs = np.flatnonzero(np.r_[True, ests[1:] != ests[:-1], True])
            for s, t in zip(runs[:-1], runs[1:]):
                best, best_err = -1, np.inf
                for r in idx[s:t]:
                    gi = int(pairs.pair_gt[r])
                    if ok[r] and gi not in taken and (best < 0 or err[r] < best_err):
                        best, best_err = gi, err[r]
                if best >= 0:
                    taken.add(best)
                    gt_est[best] = ests[s]
                    est_gt[ests[s]] = best
    return gt_est, est_gt


# ---------------------------------------------------------------------- errors
def pair_errors(tables, results, pairs: Pairs, error: str) -> np.ndarray:
    """The toolkit's MSSD (mm) or MSPD (px) of every pair, un-normalised.

    Vertices and symmetry sets per object (``misc.get_symmetry_transformations(info,
    0.01)``), raw GT rotations; MSSD is inf where ``||t_e - t_g|| >= diameter``.

    The fast kernels (:mod:`u6d_bench.metrics.bop_errors`) agree with the toolkit to a few
    ulps; every value they put within :func:`~u6d_bench.metrics.bop_toolkit_order.band`
    of a decision is recomputed in the toolkit's own order of operations
    (:mod:`u6d_bench.metrics.bop_toolkit_order`), so that each decision is the toolkit's:
    the centre-distance shortcut, every threshold of BOP19 and BOP24 (normalised and mm),
    the choice between two GT instances of nearly equal error, and non-finite values.
    """
    from u6d_bench.metrics.bop_errors import (
        extremes_first,
        hull_candidates,
        mspd_set,
        mssd_set,
    )
    from u6d_bench.metrics.bop_toolkit_order import band, center_distance
    from u6d_bench.symmetry.formats import bop_symmetry_transformations

    if error not in ("mssd", "mspd"):
        raise U6DError(f"unknown BOP error {error!r}", hint="use mssd or mspd.")
    gt = tables.gt
    P = len(pairs.pair_est)
    out = np.full(P, np.nan)
    if P == 0:
        return out
    e, g = pairs.pair_est, pairs.pair_gt
    R_e, t_e = raw_estimates(results)
    R_e, t_e = R_e[e], t_e[e]
    R_g, t_g = gt["R"][g], gt["t_mm"][g]
    obj = gt["obj_id"][g]
    if error == "mspd":
        K = _image_column(tables, "K", gt["scene_id"][g], gt["im_id"][g])
        width = _image_column(tables, "width", gt["scene_id"][g], gt["im_id"][g])
    recompute = np.zeros(P, bool)
    # Placeholder rows (NaN/inf in R or t): the toolkit's errors are NaN there (inf for
    # MSSD, whose centre-distance shortcut fails first); neither matches at any threshold.
    finite = np.isfinite(R_e).all(axis=(1, 2)) & np.isfinite(t_e).all(axis=1)
    for oid in np.unique(obj):
        sel = np.flatnonzero(obj == oid)
        info = tables.models_info[int(oid)]
        Rs, ts = bop_symmetry_transformations(info, MAX_SYM_DISC_STEP, obj=int(oid))
        pts = tables.vertices[int(oid)]
        if error == "mssd":
            diam = float(info["diameter"])
            dist = np.linalg.norm(t_e[sel] - t_g[sel], axis=1)
            for i in np.flatnonzero(np.abs(dist - diam) <= band(diam)):
                dist[i] = center_distance(t_e[sel[i]], t_g[sel[i]])
            near = dist < diam
            vals = np.where(finite[sel] | ~near, np.inf, np.nan)
            near &= finite[sel]
            s = sel[near]
            if len(s):
                big = len(s) * len(Rs) * len(pts) >= HULL_MIN_WORK
                cand = hull_candidates(pts) if big else extremes_first(pts)
                vals[near] = mssd_set(R_e[s], t_e[s], R_g[s], t_g[s], pts, Rs, ts,
                                      candidates=cand)
            out[sel] = vals
            raw_th = np.array([th * diam for th in MSSD_THRESHOLDS] + list(MSSD_MM_THRESHOLDS))
            recompute[sel] = _near_any(vals, raw_th[None, :])
        else:
            f = sel[finite[sel]]
            if len(f):
                out[f] = mspd_set(R_e[f], t_e[f], R_g[f], t_g[f], K[f], pts, Rs, ts)
            # factor * e < th with factor = 640 / width: e meets th at th * width / 640
            raw_th = np.asarray(MSPD_THRESHOLDS)[None, :] * (
                width[sel].astype(np.float64)[:, None] / 640.0)
            recompute[sel] = _near_any(out[sel], raw_th) | (~np.isfinite(out[sel]) & finite[sel])
    recompute |= _near_ties(pairs, out)
    _recompute_in_toolkit_order(tables, error, np.flatnonzero(recompute), out, obj,
                                R_e, t_e, R_g, t_g, K if error == "mspd" else None)
    return out


def _near_any(vals: np.ndarray, raw_th: np.ndarray) -> np.ndarray:
    """Finite values within the recompute band of any of their thresholds (rows of raw_th)."""
    from u6d_bench.metrics.bop_toolkit_order import band

    v = vals[:, None]
    with np.errstate(invalid="ignore"):
        return (np.abs(v - raw_th) <= band(raw_th)).any(axis=1) & np.isfinite(vals)


def _near_ties(pairs: Pairs, err: np.ndarray) -> np.ndarray:
    """Pairs of one estimate whose errors are within the band of each other.

    Greedy matching takes the GT of smallest error: two errors that round differently
    here and in the toolkit could swap which GT an estimate takes.
    """
    from u6d_bench.metrics.bop_toolkit_order import band

    out = np.zeros(len(err), bool)
    multi = np.flatnonzero(pairs.group_n_gt[pairs.pair_group] > 1)
    if len(multi) < 2:
        return out
    order = multi[np.lexsort((err[multi], pairs.pair_est[multi]))]
    same = pairs.pair_est[order[1:]] == pairs.pair_est[order[:-1]]
    a, b = err[order[:-1]], err[order[1:]]
    with np.errstate(invalid="ignore"):
        close = same & np.isfinite(a) & (np.abs(b - a) <= band(a))
    out[order[:-1][close]] = True
    out[order[1:][close]] = True
    return out


def _recompute_in_toolkit_order(tables, error, rows, out, obj, R_e, t_e, R_g, t_g, K):
    """out[rows] = the toolkit's value, computed in its order (pose_error.mssd / mspd)."""
    from u6d_bench.metrics.bop_toolkit_order import mspd_one, mssd_one, symmetry_transformations

    syms: dict[int, list] = {}
    for r in rows.tolist():
        oid = int(obj[r])
        if oid not in syms:
            syms[oid] = symmetry_transformations(tables.models_info[oid], MAX_SYM_DISC_STEP)
        pts = tables.vertices[oid]
        if error == "mssd":
            if np.isfinite(out[r]):  # inf: beyond the centre-distance shortcut
                out[r] = mssd_one(R_e[r], t_e[r], R_g[r], t_g[r], pts, syms[oid])
        else:
            out[r] = mspd_one(R_e[r], t_e[r], R_g[r], t_g[r], K[r], pts, syms[oid])


def raw_estimates(results) -> tuple[np.ndarray, np.ndarray]:
    """The estimates as the file gives them: R (E, 3, 3) unrepaired, t (E, 3) mm."""
    R = getattr(results, "R_raw", None)
    t = getattr(results, "t_mm", None)
    R = np.asarray(results.R if R is None else R, np.float64)
    t = np.asarray(results.t_m, np.float64) * 1000.0 if t is None else np.asarray(t, np.float64)
    return R, t


def _image_column(tables, col, scene, im):
    ims = tables.images
    code = {(int(a), int(b)): i for i, (a, b) in
            enumerate(zip(ims["scene_id"].tolist(), ims["im_id"].tolist()))}
    idx = np.array([code[(int(a), int(b))] for a, b in zip(scene.tolist(), im.tolist())],
                   dtype=np.int64)
    return ims[col][idx]


def normalise(tables, pairs: Pairs, error: str, err: np.ndarray, relative: bool = True):
    """eval_calc_scores.py's normalisation: MSSD / diameter, MSPD x 640 / width."""
    gt = tables.gt
    g = pairs.pair_gt
    if error == "mssd" and relative:
        diam = np.array([float(tables.models_info[int(o)]["diameter"])
                         for o in gt["obj_id"][g]], dtype=np.float64)
        return err / diam
    if error == "mspd":
        width = _image_column(tables, "width", gt["scene_id"][g], gt["im_id"][g])
        if (width <= 0).any():
            raise U6DError("MSPD needs each image's width, which the bundle lacks",
                           hint="add width/height to the dataset's camera.json and rebuild.")
        return (640.0 / width.astype(np.float64)) * err
    return err


def _require_visibility(tables, rows):
    vis = tables.gt["visib_fract"][rows]
    if np.isnan(vis).any():
        i = int(rows[np.flatnonzero(np.isnan(vis))[0]])
        raise U6DError(
            f"visib_fract of GT instance {int(tables.gt['gt_id'][i])} of scene "
            f"{int(tables.gt['scene_id'][i])} image {int(tables.gt['im_id'][i])} is unknown: "
            "the BOP protocols need scene_gt_info.json",
            hint="compute it with the toolkit's scripts/calc_gt_info.py, then rebuild.")


# ---------------------------------------------------------------------- BOP19
@dataclass(frozen=True, eq=False)
class Localization:
    """BOP19's threshold-free part: valid GT, kept estimates, pairs.

    Attributes
    ----------
    pairs : Pairs
    valid : (G,) bool
        Over the bundle's BOP GT rows (False outside the target images).
    n_targets : int
        Valid GT instances (the recall's denominator).
    """

    pairs: Pairs
    valid: np.ndarray
    n_targets: int


def localization(tables, results) -> Localization:
    """Targets, valid GT and kept estimates of BOP19 (steps 1-3 of the module docstring)."""
    gt, t19 = tables.gt, tables.targets19
    G = len(gt["obj_id"])
    gt_key = np.stack([gt["scene_id"], gt["im_id"], gt["obj_id"]], 1)
    t_key = np.stack([t19["scene_id"], t19["im_id"], t19["obj_id"]], 1)
    E = len(results)
    ekey = np.stack([results.scene_id, results.im_id, results.obj_id], 1).astype(np.int64)
    # One coding of (scene, image, object) for targets, GT and estimates.
    tk_code, gk_code, ek_code = _codes(t_key, gt_key, ekey)
    M = int(max(c.max(initial=-1) for c in (tk_code, gk_code, ek_code))) + 1
    # The toolkit keys targets by (scene, image, object): a repeated entry overrides.
    inst_count = np.zeros(M, np.int64)
    is_target = np.zeros(M, bool)
    inst_count[tk_code] = t19["inst_count"]  # numpy: the last of repeated indices wins
    is_target[tk_code] = True
    gt_target = is_target[gk_code] if G else np.zeros(0, bool)
    _require_visibility(tables, np.flatnonzero(gt_target))
    # Valid: the inst_count most visible of each target (image, object), scene_gt order on
    # equal visibility, however little visible (visib_gt_min = -1).
    vis = np.nan_to_num(gt["visib_fract"], nan=-np.inf)
    _, rank = _rank_in_group(gk_code, -vis, gt["gt_id"])
    valid = gt_target & (rank < inst_count[gk_code])
    # Estimates: those of a target, top inst_count by score (file order on ties).
    rows = np.flatnonzero(is_target[ek_code]) if E else np.zeros(0, np.int64)
    score = np.asarray(results.score, np.float64)
    line = np.asarray(results.line, np.int64)
    _, erank = _rank_in_group(ek_code[rows], -score[rows], line[rows], rows)
    kept = rows[erank < inst_count[ek_code[rows]]]
    kept_rank = np.zeros(E, np.int64)
    kept_rank[rows] = erank
    if np.isnan(score[rows]).any():
        kept = _nan_localization(ek_code, rows, score, line, inst_count, kept, kept_rank)
    gt_rows = np.flatnonzero(gt_target)
    pairs = _pairs(gt_key, ekey, kept, kept_rank[kept], gt_rows)
    return Localization(pairs=pairs, valid=valid, n_targets=int(valid.sum()))


def _nan_localization(ek_code, rows, score, line, inst_count, kept, kept_rank):
    """Kept rows and matching ranks of the targets that hold a NaN score, replayed.

    The toolkit keeps ``sorted(file-order list)[:inst_count]`` (eval_calc_errors.py) and
    matches in ``sorted(that)`` order (pose_matching.match_poses); with NaN keys the two
    sorts may disagree, so both are Python's own (:mod:`toolkit_sort`). ``kept_rank`` is
    updated in place: the matching position of each kept row of those targets.
    """
    code = ek_code[rows]
    groups = nan_groups(code, score[rows])
    file_order = np.lexsort((rows, line[rows]))
    lists = group_lists(code[file_order], rows[file_order], groups)
    keep = [kept[~np.isin(ek_code[kept], groups)]]
    for g, lst in lists.items():
        top = toolkit_sorted(lst, score)[:int(inst_count[g])]  # eval_calc_errors.py
        match_order = toolkit_sorted(top, score)  # pose_matching.match_poses
        kept_rank[match_order] = np.arange(len(match_order))
        keep.append(match_order)
    return np.sort(np.concatenate(keep))


def recall_at(loc: Localization, err_norm: np.ndarray, threshold: float) -> tuple[int, int]:
    """(matched valid GT, valid GT) at one threshold on normalised pair errors."""
    tp, n, _ = _recall_hits(loc, err_norm, threshold)
    return tp, n


def average_recall(loc: Localization, err_norm: np.ndarray, thresholds) -> dict:
    """AR over thresholds as eval_bop19_pose.py computes it.

    Parameters
    ----------
    loc : Localization
    err_norm : (P,) or (P, T) float
        Normalised errors of ``loc.pairs``; with T columns (VSD: one per tau), every
        column is scored at every threshold (tau-major, as the script loops).
    thresholds : sequence of float

    Returns
    -------
    dict
        ``average_recall``, ``recalls`` (one per (column, threshold)), ``tp_counts``,
        ``targets``.
    """
    e = np.asarray(err_norm, np.float64)
    cols = e.reshape(len(e), -1) if e.ndim > 1 else e[:, None]
    recalls, tps = [], []
    hits = np.zeros(len(loc.valid))  # per GT row: the fraction of (column, threshold) matched
    n_cells = cols.shape[1] * len(thresholds)
    for j in range(cols.shape[1]):
        for th in thresholds:
            tp, n, matched = _recall_hits(loc, cols[:, j], float(th))
            tps.append(tp)
            recalls.append(0.0 if n == 0 else tp / float(n))
            hits += matched / n_cells
    return {"average_recall": float(np.mean(recalls)), "recalls": recalls, "tp_counts": tps,
            "targets": loc.n_targets, "_hits": hits}


def _recall_hits(loc: Localization, err_norm: np.ndarray, threshold: float):
    """:func:`recall_at` and the (G,) matched valid GT rows."""
    p = loc.pairs
    ok = (err_norm < threshold) & loc.valid[p.pair_gt] if len(p.pair_gt) else np.zeros(0, bool)
    gt_est, _ = greedy_match(p, ok, err_norm, len(loc.valid), int(p.pair_est.max(initial=-1)) + 1)
    matched = loc.valid & (gt_est >= 0)
    return int(matched.sum()), loc.n_targets, matched


def per_object_average_recall(tables, loc: Localization, hits: np.ndarray) -> dict:
    """Per object (str id) the AR over its valid GT: the mean of its per-threshold recalls."""
    obj = np.asarray(tables.gt["obj_id"], np.int64)[loc.valid]
    h = hits[loc.valid]
    return {str(int(o)): float(h[obj == o].mean()) for o in np.unique(obj)}


def _average_time(results, rows: np.ndarray) -> float:
    """bop19/24_average_time_per_image: the first time seen per image, in row order."""
    t = np.asarray(results.time_s, np.float64)[rows]
    if len(rows) == 0 or (t < 0).any():
        return -1.0
    img = np.stack([results.scene_id[rows], results.im_id[rows]], 1)
    _, first = key_codes(img, return_index=True)
    return float(np.mean(t[np.sort(first)]))


def bop19(bundle, results, *, vsd=None, dataset: str | None = None) -> dict:
    """BOP19 as ``scripts/eval_bop19_pose.py``: AR_MSSD, AR_MSPD (and AR_VSD if given).

    Parameters
    ----------
    bundle : Bundle
        With raw BOP tables (:func:`tables_of`).
    results : ResultTable
    vsd : callable(tables, results, Localization) -> dict, optional
        Returns ``average_recall`` etc. of VSD (e.g. :func:`average_recall` on its
        errors); then ``bop19_average_recall`` is the mean of the three, as the script.
    dataset : str, optional
        The dataset whose rules apply (VSD's delta; default the bundle's).

    Returns
    -------
    dict
        The script's names (``bop19_average_recall_mssd``, ...; fractions in [0, 1]), the
        per-threshold recalls and match counts, and the protocol's provenance.
    """
    tables = _with_dataset(tables_of(bundle), dataset)
    loc = localization(tables, results)
    out: dict[str, Any] = {"protocol": "bop19", "script": "scripts/eval_bop19_pose.py",
           "toolkit_commit": TOOLKIT_COMMIT}
    per = {}
    for error, ths in (("mssd", MSSD_THRESHOLDS), ("mspd", MSPD_THRESHOLDS)):
        err = pair_errors(tables, results, loc.pairs, error)
        per[error] = average_recall(loc, normalise(tables, loc.pairs, error, err), ths)
        per[error]["thresholds"] = list(ths)
    if vsd is not None:
        per["vsd"] = vsd(tables, results, loc)
    hits = {k: v.pop("_hits") for k, v in per.items()}
    for k, v in per.items():
        out[f"bop19_average_recall_{k}"] = v["average_recall"]
        v["per_object"] = per_object_average_recall(tables, loc, hits[k])
    if "vsd" in per:
        out["bop19_average_recall"] = float(np.mean(
            [per["vsd"]["average_recall"], per["mssd"]["average_recall"],
             per["mspd"]["average_recall"]]))
    else:
        out["bop19_average_recall"] = None
        out["note"] = ("bop19_average_recall (the mean of VSD, MSSD and MSPD) needs AR_VSD, "
                       "not computed here")
    out["bop19_average_time_per_image"] = _average_time(results, np.arange(len(results)))
    out["per_error"] = per
    out["valid_gt"] = loc.n_targets
    out["visib_gt_min"] = -1
    out["targets"] = tables.sources.get("bop19")
    out["estimates_evaluated"] = int(len(loc.pairs.est))
    # Per GT row what the bootstrap resamples (popped by evaluate(), not in scores.json).
    out["_per_gt"] = {"scene_id": np.asarray(tables.gt["scene_id"])[loc.valid],
                      "im_id": np.asarray(tables.gt["im_id"])[loc.valid],
                      "hits": {k: h[loc.valid] for k, h in hits.items()}}
    return out
