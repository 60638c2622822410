"""Bootstrap confidence intervals and paired tests of the scores, resampling images, scenes
or blocks of consecutive frames (``--ci-unit``).

The independent unit of a benchmark is the image (instances of one image share the
lighting, clutter and the estimator's mistakes), so images are resampled with
replacement, not instances, which would overstate certainty. Every score here is a ratio
of sums over GT instances, which makes the bootstrap a matrix product:

* pooled AUC (relative) = 100 x sum_i s_i / sum_i 1, with ``s_i = max(0, 1 - e_i / thr_i)``
  the instance's own area term; recalls and BOP's AR are the same with ``s_i`` a hit (or
  the fraction of thresholds hit) and the denominator counting targets only;
* absolute AUC (VOCap, right-endpoint sum) = (sum_i s_i + r / thr) / n, ``s_i = max(0,
  1 - e_i / thr)``, where ``r`` is the largest error below the threshold (the toolbox's
  last strip): a per-image maximum, taken over the images drawn;
* mean per object = the unweighted mean of per-object ratios (objects absent from a
  resample are left out of its mean).

With the per-image sums ``S`` (images x statistics) and a multinomial count matrix ``C``
(resamples x images: how often each image is drawn), all resampled numerators are ``C @
S``. Percentile intervals (2.5 % and 97.5 %); paired tests use the same ``C`` for both
files, so the difference's interval accounts for their correlation (both scored on the
same hard images). See ``docs/evaluation.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from u6d_bench.errors import U6DError

# The resamples (units, count matrices, block lengths) live in resampling.py; their names
# stay importable from here.
from u6d_bench.evaluation.resampling import (  # noqa: F401
    BLOCK,
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    SCENES_FOR_SCENE_UNIT,
    Resampling,
    _block_counts,
    _multinomial_counts,
    _scene_of_image,
    auto_lengths_why,
    default_ci_unit,
    image_codes,
    parse_ci_unit,
    resample_images,
    resampling_for,
    with_block_lengths,
)

LEVEL = 0.95


@dataclass(frozen=True, eq=False)
class Statistic:
    """A score as a ratio of sums over GT instances.

    Attributes
    ----------
    value : (G,) float
        Each instance's contribution to the numerator (0 where not counted).
    counted : (G,) float
        Each instance's contribution to the denominator (1 or 0).
    obj : (G,) int or None
        Object ids: the score is then the mean over objects of per-object ratios.
    end : (G,) float or None
        VOCap's last strip: per instance ``e / thr`` where ``e <= thr`` (else 0); the
        maximum over the drawn instances (per object) is added to the numerator.
    """

    value: np.ndarray
    counted: np.ndarray
    obj: np.ndarray | None = None
    end: np.ndarray | None = None


def resolve_block_lengths(resampling: Resampling, ev) -> Resampling:
    """Choose ``block:auto``'s per-scene lengths from an evaluation's per-frame series
    (every other unit is returned as it is).

    The series are the linearised per-frame values ``v_t - R c_t`` of every pooled score of
    ``ev`` (:func:`score_statistics`; BOP's and per-object scores are not used); per scene
    the largest Politis-White length over them (:mod:`~u6d_bench.evaluation.block_length`).
    The CLI resolves on the first file scored and keeps the lengths for the other files,
    so that paired tests share the resamples.
    """
    from u6d_bench.evaluation.block_length import linearised_series, scene_block_lengths

    if not resampling.pending:
        return resampling
    if len(ev.errors) != len(resampling.image):
        raise U6DError("the resamples were drawn for another split",
                       hint="draw them from this evaluation's GT (resample_images).")
    n = resampling.n_images
    cols = [linearised_series(np.bincount(resampling.image, weights=s.value, minlength=n),
                              np.bincount(resampling.image, weights=s.counted, minlength=n))
            for s in score_statistics(ev).values() if s.obj is None]
    series = np.stack(cols, 1) if cols else np.zeros((n, 1))
    lengths = scene_block_lengths(series, resampling._scene_images())
    why = auto_lengths_why(lengths)
    if resampling.unit == "sn":  # its blocks only count the paired tests' zero shares
        why = f"the paired tests' share of identical resamples from blocks: {why}"
    return with_block_lengths(resampling, lengths, why)


def _per_image(x: np.ndarray, image: np.ndarray, n: int, obj_idx=None, n_obj: int = 1):
    """Sums of ``x`` per image (n, 1), or per image and object (n, n_obj)."""
    if obj_idx is None:
        return np.bincount(image, weights=x, minlength=n)[:, None]
    return np.bincount(image * n_obj + obj_idx, weights=x,
                       minlength=n * n_obj).reshape(n, n_obj)


def _max_per_image(end: np.ndarray, image: np.ndarray, n: int, obj_idx=None, n_obj: int = 1):
    """Max of ``end`` per image (n, 1), or per image and object (n, n_obj); 0 where none."""
    out = np.zeros(n * n_obj)
    code = image if obj_idx is None else image * n_obj + obj_idx
    np.maximum.at(out, code, end)
    return out.reshape(n, n_obj)


@dataclass(frozen=True, eq=False)
class PreparedStatistics:
    """Per-image sufficient statistics of several scores, for :func:`apply_weights`.

    Attributes
    ----------
    sums : (I, K) float
        Per image, every score's numerator columns, then its denominator columns (one
        column each for a pooled score, one per object for a mean per object).
    layout : dict name -> (first column, number of columns, per_object)
    ends : dict name -> (I, columns) float
        VOCap's per-image maximum end term, for the scores that have one.
    """

    sums: np.ndarray
    layout: dict
    ends: dict
    #: ``sums`` = ``unique[:, column]``: identical columns (the denominators of metrics
    #: evaluated on the same instances) are multiplied once.
    unique: np.ndarray | None = None
    column: np.ndarray | None = None


def prepare_statistics(stats: dict, image: np.ndarray, n_images: int) -> PreparedStatistics:
    """Per-image sums of every statistic (one pass over the GT instances)."""
    cols, layout, ends, at = [], {}, {}, 0
    for k, s in stats.items():
        if s.obj is None:
            oi, n_obj = None, 1
        else:
            _, oi = np.unique(s.obj, return_inverse=True)
            oi = oi.reshape(-1)
            n_obj = int(oi.max()) + 1 if len(oi) else 0
        cols += [_per_image(s.value, image, n_images, oi, n_obj),
                 _per_image(s.counted, image, n_images, oi, n_obj)]
        layout[k] = (at, n_obj, s.obj is not None)
        if s.end is not None:
            ends[k] = _max_per_image(s.end, image, n_images, oi, n_obj)
        at += 2 * n_obj
    sums = np.concatenate(cols, axis=1) if cols else np.zeros((n_images, 0))
    unique, column = np.unique(sums, axis=1, return_inverse=True)
    return PreparedStatistics(sums=sums, layout=layout, ends=ends,
                              unique=np.ascontiguousarray(unique, dtype=np.float32),
                              column=column.reshape(-1))


def apply_weights(prep: PreparedStatistics, W: np.ndarray, exact: bool = False) -> dict:
    """Every score (percent) under image weights ``W`` (B, I): name -> (B,); NaN where
    undefined (no instance counted). One matrix product for all scores: in float32 over
    the distinct columns (relative error ~1e-6, i.e. < 1e-3 points; twice as fast), or in
    float64 over all of them with ``exact`` (the point estimates)."""
    if exact or prep.unique is None:
        M = np.asarray(W, dtype=np.float64) @ prep.sums
    else:
        M = (np.asarray(W, dtype=np.float32) @ prep.unique)[:, prep.column].astype(np.float64)
    drawn = W > 0
    out = {}
    for k, (at, n, per_object) in prep.layout.items():
        num, den = M[:, at : at + n].copy(), M[:, at + n : at + 2 * n]
        if k in prep.ends:
            E = prep.ends[k]
            for j in range(n):  # VOCap's last strip: the largest drawn end term
                num[:, j] += np.where(drawn, E[None, :, j], 0.0).max(axis=1, initial=0.0)
        ok = den > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(ok, 100.0 * num / np.where(ok, den, 1.0), 0.0)
        if per_object:
            out[k] = np.where(ok.any(1), ratio.sum(1) / np.maximum(ok.sum(1), 1), np.nan)
        else:
            out[k] = np.where(ok[:, 0], ratio[:, 0], np.nan)
    return out


def evaluate_statistics(stats: dict, image: np.ndarray, n_images: int,
                        counts: np.ndarray | None = None) -> dict:
    """Each statistic (percent) under image weights ``counts`` (B, I); None = the data.

    Returns
    -------
    dict name -> (B,) float (or a float for ``counts=None``); NaN where undefined.
    """
    prep = prepare_statistics(stats, image, n_images)
    if counts is None:
        return {k: float(v[0]) for k, v in
                apply_weights(prep, np.ones((1, n_images)), exact=True).items()}
    return apply_weights(prep, np.asarray(counts, dtype=np.float64))


def score_statistics(ev) -> dict:
    """The resamplable scores of an :class:`~u6d_bench.evaluation.Evaluation`.

    Keys are ``(group, field)``: (metric, "auc_pooled"), (metric, "auc_mean_per_object"),
    (metric, "recall_0.1d"), ("ADD(-S)", "recall_0.1d"), ("bop19", "AR_MSSD"), ...
    """
    from u6d_bench.evaluation.stats import (
        ADD_OR_ADD_S,
        DIAMETER_FRACTION,
        per_gt_value,
        recall_hits,
    )

    scores, errors = ev.scores, ev.errors
    obj = errors["obj_id"].to_numpy()
    out = {}
    for name, entry in scores["metrics"].items():
        if entry.get("auc_kind") is None:
            continue
        e = errors[f"{entry['key']}_m"].to_numpy()
        counted = ~np.isnan(e)
        end = None
        thr: np.ndarray | float  # per GT (relative AUC) or one (absolute)
        with np.errstate(invalid="ignore"):
            if entry["auc_kind"] == "relative":
                thr = per_gt_value(scores, obj, "auc_threshold_m")
                s = np.clip(1.0 - e / thr, 0.0, 1.0)
            else:
                thr = float(scores["options"]["max_threshold_m"])
                inside = counted & (e <= thr)
                s = np.where(inside, 1.0 - e / thr, 0.0)
                end = np.where(inside, e / thr, 0.0)
        s = np.where(counted, s, 0.0)
        c = counted.astype(np.float64)
        out[(name, "auc_pooled")] = Statistic(s, c, end=end)
        out[(name, "auc_mean_per_object")] = Statistic(s, c, obj=obj, end=end)
    key = f"recall_{DIAMETER_FRACTION:g}d"
    for name, (hit, counted) in recall_hits(scores, errors).items():
        group = ADD_OR_ADD_S if name == ADD_OR_ADD_S else name
        out[(group, key)] = Statistic(hit, counted.astype(np.float64))
    return out


#: The per-object scores of the per-object table: the pooled score's field -> its key
#: in a per-object entry of scores.json.
PER_OBJECT_FIELDS = {"auc_pooled": "auc", "recall_0.1d": "recall_0.1d"}


def per_object_statistics(stats: dict, obj: np.ndarray) -> dict:
    """Each pooled score restricted to each object: ``(group, field, obj_id)`` ->
    Statistic (``field`` as in a per-object entry: ``auc``, ``recall_0.1d``), the
    per-object table's cells. ``obj`` is each GT instance's object id."""
    out = {}
    ids = np.unique(obj)
    for (group, field), st in stats.items():
        if st.obj is not None or field not in PER_OBJECT_FIELDS:
            continue
        for o in ids:
            m = (obj == o).astype(np.float64)
            out[(group, PER_OBJECT_FIELDS[field], int(o))] = Statistic(
                st.value * m, st.counted * m, end=None if st.end is None else st.end * m)
    return out


def bop_statistics(ev) -> tuple[dict, np.ndarray, np.ndarray]:
    """BOP19's ARs as statistics over its valid GT rows (the BOP tables', not the bundle's
    GT table): ``{("bop19", "AR_MSSD"): Statistic, ...}``, and the rows' scene and image ids.
    """
    bop = (getattr(ev, "per_gt", {}) or {}).get("bop19")
    if not bop:
        return {}, np.zeros(0, np.int64), np.zeros(0, np.int64)
    stats = {}
    for error, hits in bop["hits"].items():
        h = np.asarray(hits, np.float64)
        stats[("bop19", f"AR_{error.upper()}")] = Statistic(h, np.ones(len(h)))
    if {"vsd", "mssd", "mspd"} <= set(bop["hits"]):
        # BOP19's AR, the mean of the three ARs over the same GT rows: the ratio of the
        # rows' mean hits
        h = np.mean([np.asarray(bop["hits"][e], np.float64) for e in ("vsd", "mssd", "mspd")],
                    axis=0)
        stats[("bop19", "AR")] = Statistic(h, np.ones(len(h)))
    return stats, np.asarray(bop["scene_id"], np.int64), np.asarray(bop["im_id"], np.int64)


def _bop_images(ev, resampling, scene_id, im_id) -> np.ndarray | None:
    """The resampling's image index of each BOP row (None if an image has no bundle GT)."""
    e = ev.errors
    key = e["scene_id"].to_numpy().astype(np.int64) * (1 << 32) + e["im_id"].to_numpy()
    order = np.argsort(key, kind="stable")
    want = scene_id * (1 << 32) + im_id
    pos = np.searchsorted(key[order], want)
    pos = np.minimum(pos, max(len(key) - 1, 0))
    if len(key) == 0 or not np.array_equal(key[order][pos], want):
        return None
    return resampling.image[order][pos]


def replicates(ev, resampling: Resampling) -> tuple[dict, dict]:
    """Point estimates and (B,) resampled values of every score of ``ev`` (the per-object
    ones only through :func:`attach_intervals`)."""
    point, reps = _replicates(ev, resampling, recursive=False)[:2]
    return point, reps


class Replicates(NamedTuple):
    """What :func:`attach_intervals` returns for paired tests: the point estimates, the
    (B,) resampled values, and (unit ``sn``) every score's recursive estimates on the
    first t frames for the prefix lengths ``prefixes``
    (:mod:`~u6d_bench.evaluation.self_normalized`)."""

    point: dict
    reps: dict
    recursive: dict
    prefixes: np.ndarray | None = None


def _replicates(ev, resampling: Resampling, per_object: bool = False,
                recursive: bool = True) -> Replicates:
    from u6d_bench.evaluation import self_normalized as sn

    stats = score_statistics(ev)
    if per_object:
        stats.update(per_object_statistics(stats, ev.errors["obj_id"].to_numpy()))
    if len(ev.errors) != len(resampling.image):
        raise U6DError("the resamples were drawn for another split",
                       hint="draw them from this evaluation's GT (resample_images).")
    groups = [(stats, resampling.image)]
    bop, scene, im = bop_statistics(ev)
    if bop:
        image = _bop_images(ev, resampling, scene, im)
        if image is not None:  # else a BOP target image has no bundle GT: no BOP intervals
            groups.append((bop, image))
    n = resampling.n_images
    prefixes = sn.prefix_lengths(n) if recursive and resampling.unit == "sn" else None
    point, reps, rec = {}, {}, {}
    for group, image in groups:
        prep = prepare_statistics(group, image, n)
        point.update({k: float(v[0]) for k, v in apply_weights(
            prep, np.ones((1, n)), exact=True).items()})
        parts = [apply_weights(prep, block) for block in resampling.blocks()]
        reps.update({k: np.concatenate([p[k] for p in parts]) for k in group})
        if prefixes is not None:
            parts = [apply_weights(prep, W, exact=True) for W in sn.prefix_weights(n, prefixes)]
            rec.update({k: np.concatenate([p[k] for p in parts]) for k in group})
    det = (getattr(ev, "per_gt", {}) or {}).get("bop24")
    if det:
        from u6d_bench.evaluation.bootstrap_ap import resampled_maps

        det_image = _bop_images(ev, resampling, np.asarray(det["est_scene"], np.int64),
                                np.asarray(det["est_im"], np.int64))
        gt_image = _bop_images(ev, resampling, np.asarray(det["gt_scene"], np.int64),
                               np.asarray(det["gt_im"], np.int64))
        if det_image is not None and gt_image is not None:
            ones = np.ones((1, resampling.n_images))
            point.update({("bop24", k): float(v[0]) for k, v in
                          resampled_maps(det, det_image, gt_image, ones).items()})
            parts = [resampled_maps(det, det_image, gt_image, b) for b in resampling.blocks()]
            for k in parts[0] if parts else {}:
                reps[("bop24", k)] = np.concatenate([p[k] for p in parts])
            if prefixes is not None:
                parts = [resampled_maps(det, det_image, gt_image, W)
                         for W in sn.prefix_weights(n, prefixes)]
                for k in parts[0] if parts else {}:
                    rec[("bop24", k)] = np.concatenate([p[k] for p in parts])
    return Replicates(point, reps, rec, prefixes)


def _interval(x: np.ndarray, level: float) -> tuple[float | None, float | None]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return None, None
    a = (1.0 - level) / 2.0
    lo, hi = np.percentile(x, [100 * a, 100 * (1 - a)])
    return float(lo), float(hi)


def _nest(flat: dict) -> dict:
    out: dict = {}
    for (group, field), v in flat.items():
        out.setdefault(group, {})[field] = v
    return out


#: Resampled differences within this many points of 0 count as exactly 0 (the float32
#: products of two identical columns can differ in the last bits).
ZERO_DIFFERENCE = 1e-6


def unit_words(resampling: Resampling) -> str:
    """The resampling unit in words: ``images``, ``scenes``, ``blocks of 20 frames``."""
    if resampling.unit == "image":
        return f"{resampling.n_images} images"
    if resampling.unit == "scene":
        return f"{resampling.n_scenes} scenes"
    scenes = f"{resampling.n_scenes} scene{'s' if resampling.n_scenes > 1 else ''}"
    if resampling.unit == "sn":
        return f"the frames of {scenes} in order ({resampling.n_images} images)"
    if resampling.lengths is not None:
        v = resampling.lengths
        size = str(v[0]) if len(set(v)) == 1 else f"{min(v)}-{max(v)}"
        return (f"blocks of {size} consecutive frames (chosen per scene) within each of "
                f"{resampling.n_scenes} scene{'s' if resampling.n_scenes > 1 else ''} "
                f"({resampling.n_images} images)")
    return (f"blocks of {resampling.block_length} consecutive frames within each of "
            f"{resampling.n_scenes} scene{'s' if resampling.n_scenes > 1 else ''} "
            f"({resampling.n_images} images)")


#: The method of unit ``sn`` in scores.json.
SN_METHOD = ("self-normalized intervals from the recursive estimates over the frames of "
             "each scene in im_id order, scenes one after another (Lobato 2001; Shao "
             "2010); block:auto's resamples only for the paired tests' zero_share")


def method_info(resampling: Resampling, level: float = LEVEL) -> dict:
    kind = {"image": "percentile bootstrap over images (with replacement)",
            "scene": "percentile bootstrap over scenes (with replacement), each with all "
                     "its images", "sn": SN_METHOD}.get(resampling.unit,
                                       "percentile circular block bootstrap over the frames "
                                       "of each scene (im_id order)")
    return {
        "method": kind,
        "unit": resampling.unit,
        "unit_reason": resampling.reason,
        "images": resampling.n_images,
        "scenes": resampling.n_scenes,
        "resamples": resampling.n_resamples,
        "seed": resampling.seed,
        "level": level,
        **({"block_lengths": list(resampling.lengths)} if resampling.lengths is not None
           else {}),
    }


def attach_intervals(ev, resampling: Resampling, level: float = LEVEL) -> Replicates:
    """Set ``ev.scores["confidence_intervals"]`` and return the replicates (for paired
    tests): what ``u6d-eval --ci`` and ``u6d_bench.evaluate(..., ci=True)`` both do."""
    reps = _replicates(ev, resampling, per_object=True)
    ev.scores["confidence_intervals"] = confidence_intervals(ev, resampling, level, reps=reps)
    return reps


def confidence_intervals(ev, resampling: Resampling, level: float = LEVEL,
                         reps: tuple | None = None) -> dict:
    """The ``confidence_intervals`` block of scores.json for one evaluation.

    Unit ``sn``: self-normalized intervals (estimate +- ``sqrt(q D / n)`` from the
    recursive estimates, :mod:`~u6d_bench.evaluation.self_normalized`, within 0-100)
    instead of the percentiles (each such interval has ``"interval":
    "self-normalized"``).

    Returns
    -------
    dict
        The method (resamples, seed, level, images) and ``intervals``: group -> field ->
        {"estimate", "low", "high"} (percent); with :func:`attach_intervals`' replicates
        also ``per_object``: group -> field (``auc``, ``recall_0.1d``) -> object id ->
        the same (the per-object table's cells).
    """
    from u6d_bench.evaluation import self_normalized as sn

    if reps is None or (resampling.unit == "sn" and len(reps) < 3):
        reps = _replicates(ev, resampling)
    point, rep = reps[0], reps[1]
    recursive = reps[2] if len(reps) > 2 else {}
    n = resampling.n_images
    flat = {}
    for k, v in rep.items():
        if k in recursive:
            if not np.isfinite(point[k]):  # undefined score (nothing counted): no interval
                flat[k] = {"estimate": point[k], "low": None, "high": None,
                           "interval": "self-normalized"}
                continue
            h = sn.half_width(sn.normaliser(recursive[k], reps[3], n, point[k]), n, level)
            flat[k] = {"estimate": point[k], "low": max(0.0, point[k] - h),
                       "high": min(100.0, point[k] + h), "interval": "self-normalized"}
            continue
        lo, hi = _interval(v, level)
        flat[k] = {"estimate": point[k], "low": lo, "high": hi}
    per_object = {k: flat.pop(k) for k in [k for k in flat if len(k) == 3]}
    out = {**method_info(resampling, level), "intervals": _nest(flat)}
    if per_object:
        nested: dict = {}
        for (group, field, o), v in per_object.items():
            nested.setdefault(group, {}).setdefault(field, {})[str(o)] = v
        out["per_object"] = nested
    return out


def paired_test(reps_a: tuple, reps_b: tuple, resampling: Resampling,
                level: float = LEVEL) -> dict:
    """Paired bootstrap of A - B per score over the same resamples (the same unit).

    Parameters
    ----------
    reps_a, reps_b : the :func:`replicates` (or :func:`attach_intervals`) of two
        evaluations of the same split. Unit ``sn`` with :func:`attach_intervals`'
        replicates: the differences get self-normalized intervals and p-values (the
        limit's tail beyond their ``U``, at least
        :data:`~u6d_bench.evaluation.self_normalized.MIN_P`) from the differences of the
        two files' recursive estimates; ``zero_share`` still counts the block resamples.

    Returns
    -------
    dict
        The method and ``differences``: group -> field -> {"difference" (A - B, points),
        "low", "high", "significant" (the interval excludes 0), "p_value" (two-sided
        bootstrap: twice the smaller share of resampled differences on either side of 0),
        "zero_share" (share of resamples where A - B is exactly 0), "almost_identical"
        (``zero_share`` >= (1 - level) / 2: the files differ in so few images that that
        many resamples miss them all, so an end of the interval is exactly 0 and the
        p-value counts those zeros on both sides; neither means anything then, and the
        difference is never "significant")}. :func:`adjust_paired` adds Holm-adjusted
        p-values.
    """
    from u6d_bench.evaluation import self_normalized as sn

    pa, ra = reps_a[0], reps_a[1]
    pb, rb = reps_b[0], reps_b[1]
    sa: dict = reps_a[2] if len(reps_a) > 2 else {}
    sb: dict = reps_b[2] if len(reps_b) > 2 else {}
    n = resampling.n_images
    flat = {}
    for k in ra:
        if k not in rb or len(k) == 3:  # per-object scores: intervals only, not tested
            continue
        d = ra[k] - rb[k]
        fin = d[np.isfinite(d)]
        zero = float(np.mean(np.abs(fin) <= ZERO_DIFFERENCE)) if len(fin) else 0.0
        same = zero >= (1.0 - level) / 2.0
        lo: float | None
        hi: float | None
        p: float | None
        if k in sa and k in sb and len(sa[k]) == len(sb[k]) and np.isfinite(pa[k] - pb[k]):
            diff = pa[k] - pb[k]
            norm = sn.normaliser(sa[k] - sb[k], reps_a[3], n, diff)
            h = sn.half_width(norm, n, level)
            lo, hi = diff - h, diff + h
            p = sn.p_value(sn.statistic(diff, norm, n))
        else:
            lo, hi = _interval(d, level)
            p = (min(1.0, 2.0 * min(float(np.mean(fin <= 0)), float(np.mean(fin >= 0))))
                 if len(fin) else None)
        flat[k] = {"difference": pa[k] - pb[k], "low": lo, "high": hi,
                   "significant": bool(not same and lo is not None and hi is not None
                                       and (lo > 0 or hi < 0)),
                   "p_value": p, "zero_share": zero, "almost_identical": same,
                   **({"interval": "self-normalized"} if k in sa and k in sb else {})}
    return {**method_info(resampling, level), "differences": _nest(flat)}


def holm(p_values) -> np.ndarray:
    """Holm's step-down adjusted p-values (same order; controls the family-wise error)."""
    p = np.asarray(p_values, dtype=np.float64)
    m = len(p)
    if m == 0:
        return p
    order = np.argsort(p, kind="stable")
    adj = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out = np.empty(m)
    out[order] = np.minimum(adj, 1.0)
    return out


def adjust_paired(tests: dict, level: float = LEVEL) -> dict:
    """Holm-adjust every p-value of several :func:`paired_test` blocks at once (in place).

    The family is every (pair, score) tested together, the almost identical ones left out
    (they get no p): each entry gets ``p_holm`` and ``significant_holm`` (``p_holm`` <
    1 - level), each block ``tests`` (the family's size) and ``adjustment``.
    """
    entries = [v for block in tests.values() for fields in block["differences"].values()
               for v in fields.values() if v["p_value"] is not None
               and not v["almost_identical"]]
    adj = holm([v["p_value"] for v in entries])
    for v, a in zip(entries, adj):
        v["p_holm"] = float(a)
        v["significant_holm"] = bool(a < 1.0 - level)
    for block in tests.values():
        block["tests"] = len(entries)
        block["adjustment"] = "Holm over every (pair, score) tested together"
        for fields in block["differences"].values():
            for v in fields.values():
                v.setdefault("p_holm", None)
                v.setdefault("significant_holm", False)
    return tests
