"""Bundle + results -> one errors table (pandas) and the scores derived from it.

Steps (see ``docs/evaluation.md``):

1. group estimates and GT by (scene_id, im_id, obj_id); keep the top-n estimates by score
   per group (n = GT instances), the rest are *extra* (:mod:`u6d_bench.evaluation.match`);
2. evaluate each metric on every (kept estimate, GT instance) pair of the group, batched
   per object (one call per object and metric over all its pairs);
3. match greedily in score order by the smallest error, per metric (BOP's rule); a GT
   instance without a match has error ``inf`` and stays in the denominator;
4. AUC per metric (relative: 0.5 x box diagonal per object, normalised and pooled; or
   absolute: the YCB-V toolbox's VOCap with a fixed threshold), pooled and per object
   (:mod:`u6d_bench.evaluation.summary`);
5. optionally the BOP protocols, exactly as the BOP toolkit (:mod:`u6d_bench.evaluation.bop`).

:func:`evaluate` runs these as stages: ``_pair`` (steps 1-2), ``_error_table`` (step 3,
errors.csv's table), ``_counts``, the summaries of :mod:`~u6d_bench.evaluation.summary`
(step 4), then the analysis, the BOP protocols and the statistics of
:mod:`~u6d_bench.evaluation.stats`, in that order (the key order of ``scores.json``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.evaluation.bop import vsd_step as _vsd_callable  # noqa: F401 (old name)

# Candidates, candidates, _call, _proper and pair_errors are re-exported: the old paths.
from u6d_bench.evaluation.match import Candidates, assign, candidates  # noqa: F401
from u6d_bench.evaluation.pairs import _call, _proper, join, pair_errors  # noqa: F401
from u6d_bench.evaluation.pairs import gt_keys as _gt_keys
from u6d_bench.evaluation.summary import (
    AUCOptions,
    matched_gt,
    metric_summaries,
    object_summaries,
    relative_thresholds,
)
from u6d_bench.files import sha256_file
from u6d_bench.geometry.jit import kernel_job
from u6d_bench.keys import key_codes

# The metric catalogue is the one description of every metric; ALIASES, DISPLAY,
# DEFAULT_METRICS, FINITE_ONLY, metric_key and display_name stay importable from here.
from u6d_bench.metrics.registry import ALIASES as ALIASES
from u6d_bench.metrics.registry import DEFAULT_METRICS as DEFAULT_METRICS
from u6d_bench.metrics.registry import DISPLAY as DISPLAY
from u6d_bench.metrics.registry import FINITE_ONLY as FINITE_ONLY
from u6d_bench.metrics.registry import (
    default_metrics,
    display_name,
    metric_key,
)
from u6d_bench.records import ResultTable
from u6d_bench.results.read import InvalidResultFile

if TYPE_CHECKING:
    import pandas as pd

    from u6d_bench.metrics.auc import AUCResult

#: Pairs per metric call: bounds memory (pairs x points x 3 floats) and paces progress.
CHUNK = 20000
FORMAT = "u6d-scores"
FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The outcome of :func:`evaluate`.

    Attributes
    ----------
    errors : pandas.DataFrame
        One row per GT instance: ids, object name, per metric the matched error in its
        unit (``<metric>_m`` and ``<metric>_mm``, ``_px`` or ``_deg``, inf = missing) and
        the result-file line of the matched estimate (``<metric>_line``, 0 = none).
    scores : dict
        The content of ``scores.json`` (see ``docs/evaluation.md``).
    aucs : dict[str, AUCResult]
        Per metric (display name) the AUC with its curves, for plots.
    """

    errors: pd.DataFrame
    scores: dict
    aucs: dict[str, AUCResult] = field(default_factory=dict)
    #: Seconds spent per stage and per metric (not in scores.json: not reproducible).
    timings: dict = field(default_factory=dict)
    #: Per-GT arrays the bootstrap resamples beyond ``errors`` (BOP19: ``bop19_valid``,
    #: ``bop19_hits_MSSD``/``_MSPD``, the fraction of thresholds matched).
    per_gt: dict = field(default_factory=dict)


def _unit(key: str) -> str:
    from u6d_bench.metrics.registry import METRICS

    return METRICS[key].unit


class _Paired(NamedTuple):
    """The pairing stage's outcome: candidates and every pair's error per metric."""

    #: Kept estimates, extras and the (estimate, GT) pairs.
    cand: Candidates
    #: Per metric key, each pair's error in the metric's unit (NaN: not defined).
    errors: dict[str, np.ndarray]
    #: Per metric key, the objects it skipped {obj_id: reason}.
    excluded: dict[str, dict[int, str]]


class _ErrorTable(NamedTuple):
    """The matching stage's outcome: the per-GT errors, as a table and per metric."""

    #: errors.csv: one row per GT instance (see :class:`Evaluation`).
    errors: pd.DataFrame
    #: Per metric key, the matched error per GT instance in the metric's unit
    #: (``inf`` missing, NaN where the metric skips the object).
    per_gt: dict[str, np.ndarray]
    #: The first metric's matched estimate (row of the result table) per GT instance, -1
    #: missing: the error analysis reads it here instead of joining the results again.
    first_match: np.ndarray


class _Counts(NamedTuple):
    """``scores["counts"]`` and the images with estimates."""

    #: ``scores["counts"]``: GT, estimates, matched, missing, extra, images.
    counts: dict[str, int]
    #: The first result row of each image with estimates (its time is the image's).
    image_first: np.ndarray


def _check_options(auc: str, max_threshold_m: float) -> None:
    """Refuse an unknown AUC kind or a non-positive absolute threshold (metres)."""
    if auc not in ("relative", "absolute"):
        raise U6DError(f"unknown AUC kind {auc!r}", hint="use relative or absolute.")
    if not (math.isfinite(max_threshold_m) and max_threshold_m > 0):
        raise U6DError(f"max threshold must be a positive number of metres, got "
                       f"{max_threshold_m}")


def _kernel_work(bundle, results: ResultTable) -> int:
    """The evaluation's kernel work for :func:`~u6d_bench.geometry.jit.kernel_job`:
    estimates x the most evaluation points of an object (each metric moves every point
    of each estimate)."""
    points = max((len(o.points) for o in bundle.objects.values()), default=0)
    return len(results) * points


def _check_arguments(bundle, results) -> None:
    """Refuse swapped or unread arguments with the call that takes them.

    :func:`evaluate_table` takes (bundle, ResultTable); the notebook API's
    ``u6d_bench.evaluate`` takes (results, bundle) and reads files and DataFrames."""
    is_bundle = hasattr(bundle, "gt") and hasattr(bundle, "objects")
    if isinstance(bundle, ResultTable) or (
            not is_bundle and hasattr(results, "gt") and hasattr(results, "objects")):
        raise U6DError(
            "evaluate_table(bundle, results): the arguments are swapped (the bundle "
            "comes first, then the ResultTable)",
            hint="call evaluate_table(bundle, table), or u6d_bench.evaluate(results, "
                 "bundle), the notebook API, which takes them in the other order.")
    if not (hasattr(results, "t_m") and hasattr(results, "line")):  # a ResultTable's columns
        raise U6DError(
            f"evaluate_table(bundle, results) needs a ResultTable as results, got "
            f"{type(results).__name__}",
            hint="read a file with u6d_bench.results.read_results(path, bundle=bundle), "
                 "or score a file, DataFrame or arrays with u6d_bench.evaluate(results, "
                 "bundle) (the notebook API) or evaluate_file(path, bundle).")
    if not is_bundle:
        raise U6DError(
            f"evaluate_table(bundle, results) needs a loaded Bundle, got "
            f"{type(bundle).__name__}",
            hint="load it with u6d_bench.load_bundle(name_or_path).")


def _metric_keys(metrics: Sequence[str] | None) -> list[str]:
    """Registry keys of the requested metrics (default ones if none), deduplicated."""
    names = list(metrics) if metrics else list(default_metrics())
    return list(dict.fromkeys(metric_key(m) for m in names))


def _object_names(bundle) -> dict[int, str]:
    """obj_id -> object name of the bundle."""
    if hasattr(bundle, "names"):
        return bundle.names
    return {i: o.name for i, o in bundle.objects.items()}


def _pair(bundle, results: ResultTable, keys: Sequence[str], *,
          continuous_steps: int | None, progress: Callable[[int, int], None] | None,
          timings: dict[str, float], t_start: float) -> _Paired:
    """Group estimates and GT, keep the top-n per group and evaluate every pair.

    Parameters
    ----------
    t_start : float
        ``time.perf_counter()`` at the start of the evaluation (``timings["candidates"]``
        is measured from there).
    progress : callable(done, total), optional
        Called as pairs are evaluated (units: pair x metric).
    timings : dict
        Seconds per stage and metric, filled in.
    """
    cand = join(_gt_keys(bundle.gt), results)
    timings["candidates"] = time.perf_counter() - t_start
    total = len(cand.pair_est) * len(keys)
    done = [0]

    def tick(n):
        done[0] += n
        if progress is not None:
            progress(done[0], max(total, done[0]))

    errs, excluded = pair_errors(keys, bundle, results, cand.pair_est, cand.pair_gt,
                                 continuous_steps=continuous_steps, progress=tick,
                                 timings=timings)
    return _Paired(cand, errs, excluded)


def _error_table(bundle, results: ResultTable, paired: _Paired, keys: Sequence[str],
                 names: dict[int, str]) -> _ErrorTable:
    """Match per metric and lay the per-GT errors out as errors.csv's table.

    Each metric's matched error is in its unit (``<key>_m`` and ``<key>_mm`` for metres,
    else ``<key>_px`` or ``<key>_deg``); ``<key>_line`` is the matched estimate's line in
    the result file (0: none). Objects the metric skips get NaN.
    """
    import pandas as pd

    gt = bundle.gt
    G = len(gt)
    table = {
        "scene_id": gt.scene_id, "im_id": gt.im_id, "obj_id": gt.obj_id,
        "obj_name": np.array([names.get(int(o), "") for o in gt.obj_id], dtype=object),
        "gt_index": np.arange(G),
        "visib_fract": gt.visib_fract,
    }
    per_gt = {}
    first_match = np.full(G, -1, dtype=np.int64)
    for i, k in enumerate(keys):
        gt_err, gt_est = assign(paired.cand, paired.errors[k], G)
        if i == 0:
            first_match = np.asarray(gt_est, dtype=np.int64)
        gt_err[np.isin(gt.obj_id, list(paired.excluded[k]))] = np.nan
        per_gt[k] = gt_err
        unit = _unit(k)
        if unit == "m":
            table[f"{k}_m"] = gt_err
            table[f"{k}_mm"] = gt_err * 1000.0
        else:
            table[f"{k}_{unit}"] = gt_err
        line = np.zeros(G, dtype=np.int64)
        line[gt_est >= 0] = results.line[gt_est[gt_est >= 0]]
        table[f"{k}_line"] = line
    return _ErrorTable(pd.DataFrame(table), per_gt, first_match)


def _counts(bundle, results: ResultTable, cand: Candidates) -> _Counts:
    """``scores["counts"]`` (matching is threshold-free: every kept estimate is matched)."""
    G = len(bundle.gt)
    n_kept = len(cand.kept)
    extra_mask = cand.extra
    est_group_has_gt = cand.group_size[cand.est_group] > 0
    # The images with estimates, encoded once for their count and their times.
    (_, img_first) = key_codes(np.stack([results.scene_id, results.im_id], 1),
                               return_index=True)
    counts = {
        "gt": G,
        "estimates": len(results),
        "matched": n_kept,
        "missing": G - n_kept,
        "extra": int(extra_mask.sum()),
        "extra_beyond_top_n": int((extra_mask & est_group_has_gt).sum()),
        "extra_without_gt": int((extra_mask & ~est_group_has_gt).sum()),
        "images_in_split": len(bundle.images),
        "images_with_estimates": len(img_first),
    }
    return _Counts(counts, img_first)


def _mean_time_per_image(results: ResultTable, image_first: np.ndarray) -> float | None:
    """Mean of the images' times in seconds (None if any is unknown or none is there)."""
    if not len(results):
        return None
    t_img = results.time_s[image_first]
    return float(np.mean(t_img)) if (t_img >= 0).all() else None


def _bundle_entry(bundle) -> dict:
    """``scores["bundle"]``: which split was scored."""
    m = bundle.manifest
    return {
        "split": bundle.split,
        "source": m.get("source"),
        "source_split": m.get("source_split"),
        "camera": m.get("camera"),
        "sha256": getattr(bundle, "sha256", ""),
        "path": None if bundle.path is None else str(bundle.path),
        "format_version": m.get("format_version"),
        "built_with": m.get("package_version"),
    }


def _options_entry(keys: Sequence[str], auc: AUCOptions, *, bop19: bool, bop24: bool,
                   continuous_steps: int | None) -> dict:
    """``scores["options"]``: the metrics and options the scores were computed with."""
    relative = auc.kind == "relative"
    return {
        "metrics": [display_name(k) for k in keys],
        "auc": auc.kind,
        "auc_threshold": auc.threshold if relative else None,
        "auc_factor": auc.factor if relative else None,
        "max_threshold_m": auc.max_threshold_m if auc.kind == "absolute" else None,
        "bop19": bool(bop19),
        "bop24": bool(bop24),
        "continuous_steps": continuous_steps,
        "matching": "per (scene_id, im_id, obj_id): top-n by score (n = GT instances), "
                    "greedy in score order by smallest error; unmatched GT = inf",
    }


def evaluate(
    bundle,
    results: ResultTable,
    *,
    metrics: Sequence[str] | None = None,
    auc: str = "relative",
    max_threshold_m: float = 0.1,
    threshold: str = "box_diagonal",
    factor: float = 0.5,
    bop19: bool = False,
    bop24: bool = False,
    continuous_steps: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    results_info: dict | None = None,
    vsd: bool | None = None,
    data_root: str | Path | None = None,
    bop_results: ResultTable | None = None,
    bop_rules: dict | None = None,
) -> Evaluation:
    """Score a result table against a bundle (public name :func:`evaluate_table`).

    The notebook API's ``u6d_bench.evaluate(results, bundle) -> Scores`` is the entry
    point for files, DataFrames and arrays; this lower-level call takes a loaded bundle
    and a :class:`~u6d_bench.records.ResultTable`, **in that order**, and returns the
    whole :class:`Evaluation` (errors table, curves). Swapped arguments are refused with
    a message that says so.

    Parameters
    ----------
    bundle : Bundle
        The split (GT, objects with evaluation points, symmetry specs, cameras).
    results : ResultTable
        Estimates in metres (from :func:`~u6d_bench.results.read_results`).
    metrics : sequence of str, optional
        Command-line or registry names (default ADD, ADD-S, IADD, ACPD; ACPD and MCPD
        skip objects without a finite symmetry group).
    auc : "relative" or "absolute"
        Relative: threshold ``factor`` x ``threshold`` (box diagonal or diameter) per
        object, errors normalised and pooled. Absolute: the YCB-V toolbox's VOCap with
        ``max_threshold_m``.
    bop19, bop24 : bool
        Also run the BOP protocols (``scripts/eval_bop19_pose.py``'s average recalls,
        ``scripts/eval_bop24_pose.py``'s mAPs) on the bundle's raw BOP tables.
    vsd : bool, optional
        BOP19's AR_VSD (needs depth: the bundle's ``vsd/`` members or ``data_root``).
        True: required (a U6DError naming the fixes when there is no depth); False:
        skipped; None (default): computed when depth is there.
    data_root : path, optional
        A BOP tree to read depth images and meshes from instead of the bundle.
    continuous_steps : int, optional
        Sample continuous symmetries at this many angles for ACPD/MCPD (and pass it to
        IADD, which is otherwise exact).
    progress : callable(done, total), optional
        Called as pairs are evaluated (units: pair x metric).
    results_info : dict, optional
        Provenance of the results (path, sha256, rows, dropped rows) for ``scores.json``.
    bop_results : ResultTable, optional
        The rows the BOP protocols score, where they differ from ``results`` (the file
        read with the toolkit's rules: ``ValidationReport.bop_table``); default
        ``results``.
    bop_rules : dict, optional
        Whose dataset rules the BOP protocols apply
        (:func:`u6d_bench.evaluation.bop.dataset_rules`; default the bundle's).

    Returns
    -------
    Evaluation

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    >>> bundle = toy_bundle()  # a 10 cm cube in 2 images
    >>> estimates = toy_estimates()  # image 0 only, 1 cm off
    >>> from u6d_bench.evaluation import evaluate_table
    >>> ev = evaluate_table(bundle, estimates, metrics=["ADD", "ADD-S"])
    >>> ev.errors["add_mm"].round(3).tolist()  # per GT instance; inf = no estimate
    [10.0, inf]
    >>> ev.scores["counts"]["missing"], round(ev.scores["metrics"]["ADD"]["auc_pooled"], 3)
    (1, 44.226)
    """
    from u6d_bench import __version__
    from u6d_bench.evaluation.analysis import error_analysis
    from u6d_bench.evaluation.stats import add_statistics

    _check_arguments(bundle, results)
    _check_options(auc, max_threshold_m)
    with kernel_job(_kernel_work(bundle, results)):
        options = AUCOptions(auc, max_threshold_m, threshold, factor)
        keys = _metric_keys(metrics)
        names = _object_names(bundle)
        gt = bundle.gt
        timings: dict[str, float] = {}
        t_start = time.perf_counter()
        paired = _pair(bundle, results, keys, continuous_steps=continuous_steps,
                       progress=progress, timings=timings, t_start=t_start)
        t_match = time.perf_counter()
        table = _error_table(bundle, results, paired, keys, names)
        timings["matching"] = time.perf_counter() - t_match

        counted = _counts(bundle, results, paired.cand)
        obj_ids = sorted({int(o) for o in np.unique(gt.obj_id)})
        thresholds = relative_thresholds(bundle, obj_ids, options)
        per_object = object_summaries(
            bundle, obj_ids, gt.obj_id, matched_gt(paired.cand, table.per_gt, keys, len(gt)),
            results.obj_id[paired.cand.extra], names, thresholds)
        metric_scores, aucs = metric_summaries(keys, table.per_gt, gt.obj_id, paired.excluded,
                                               names, options, thresholds)
        scores = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "package_version": __version__,
            "results": dict(results_info or {}),
            "bundle": _bundle_entry(bundle),
            "options": _options_entry(keys, options, bop19=bop19, bop24=bop24,
                                      continuous_steps=continuous_steps),
            "counts": counted.counts,
            "mean_time_per_image_s": _mean_time_per_image(results, counted.image_first),
            "per_object": per_object,
            "metrics": metric_scores,
        }
        scores["analysis"] = error_analysis(table.errors, bundle, results, scores,
                                            matched=table.first_match if keys else None)
        per_gt_extra: dict = {}
        if bop19 or bop24:
            from u6d_bench.evaluation.bop import protocol_scores

            entries, per_gt_extra = protocol_scores(
                bundle, results if bop_results is None else bop_results, bop19=bop19,
                bop24=bop24, vsd=vsd, data_root=data_root, timings=timings, rules=bop_rules)
            scores.update(entries)
        add_statistics(scores, table.errors)  # recall at 0.1 d, ADD(-S), error statistics
        timings["total"] = time.perf_counter() - t_start
        return Evaluation(errors=table.errors, scores=scores, aucs=aucs, timings=timings,
                          per_gt=per_gt_extra)


#: The lower-level call's public name: a bundle and a ResultTable in, the whole
#: :class:`Evaluation` out. Named apart from the notebook API's ``u6d_bench.evaluate``
#: (results, bundle) -> Scores, whose argument order is the opposite; ``evaluate`` here
#: stays as the old name of the same function (both refuse swapped arguments, saying so).
evaluate_table = evaluate


#: The old name of :func:`u6d_bench.files.sha256_file` (a result file's digest in scores.json).
sha256_of = sha256_file


def score_results(
    results_path: str | Path,
    bundle,
    *,
    skip_invalid_rows: bool = False,
    **options,
) -> dict:
    """Validate, read and score one result file: the ``scores.json`` content.

    Parameters
    ----------
    results_path : str or Path
        The BOP19 CSV (``.csv`` or ``.csv.gz``).
    bundle : Bundle or str or Path
        The split (a loaded bundle or a bundle file).
    skip_invalid_rows : bool
        Drop invalid rows (counted in ``results.dropped_invalid_rows``) instead of
        refusing the file.
    **options
        Passed to :func:`evaluate` (metrics, auc, max_threshold_m, bop19, ...).

    Returns
    -------
    dict
        Exactly what ``u6d-eval`` writes to ``scores.json``.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    >>> bundle = toy_bundle()  # a 10 cm cube in 2 images
    >>> estimates = toy_estimates()  # image 0 only, 1 cm off
    >>> import tempfile
    >>> from pathlib import Path
    >>> from u6d_bench.evaluation import score_results
    >>> from u6d_bench.results import write_results
    >>> folder = Path(tempfile.mkdtemp())
    >>> path = write_results(folder / "results.csv", estimates)
    >>> scores = score_results(path, bundle, metrics=["ADD"])
    >>> scores["results"]["rows"], round(scores["metrics"]["ADD"]["auc_pooled"], 3)
    (1, 44.226)
    """
    return evaluate_file(results_path, bundle, skip_invalid_rows=skip_invalid_rows,
                         **options).scores


def evaluate_file(
    results_path: str | Path, bundle, *, skip_invalid_rows: bool = False,
    units_ok: bool = True, on_accepted: Callable[[object], None] | None = None, **options
) -> Evaluation:
    """:func:`score_results`, returning the whole :class:`Evaluation`.

    The file is parsed once: validated, then its valid rows scored.

    With ``bop19``/``bop24`` the file is read with the toolkit's rules
    (``validate_file(..., bop=True)``): the BOP protocols score every row the toolkit's
    scripts read (``results.bop_rows``), the default metrics the rows they can score;
    the dataset rules come from the file's name where it is named the BOP way.

    Parameters
    ----------
    units_ok : bool
        Score a file whose translations look like another unit than mm (a validation
        warning); False refuses it (``InvalidResultFile`` with ``reason="units"``).
    on_accepted : callable(ValidationReport), optional
        Called once the file is accepted, before scoring (``u6d-eval`` says there how
        many rows it dropped and how many warnings there are).

    Raises
    ------
    InvalidResultFile
        The file is refused; ``.report`` holds every problem found.
    """
    from u6d_bench.results import checked_table, validate_file
    from u6d_bench.results.units import KIND as UNITS_KIND

    if isinstance(bundle, (str, Path)):
        from u6d_bench.datasets.bundle import load_bundle

        bundle = load_bundle(bundle)
    path = Path(results_path)
    bop = bool(options.get("bop19") or options.get("bop24"))
    from u6d_bench.datasets.store import splits_holding

    report = validate_file(path, bundle=bundle, bop=bop,
                           suggest_splits=lambda keys: splits_holding(keys, exclude=bundle))
    # raises with the first problem unless rows may be dropped
    table = checked_table(report, skip_invalid_rows=skip_invalid_rows, warn=False)
    units = [w for w in report.warnings if w.kind == UNITS_KIND]
    if units and not units_ok:
        raise InvalidResultFile(
            f"not scored, its translations look like another unit: {units[0].message}",
            report=report, reason="units", path=path, line=units[0].line,
            hint=f"{units[0].fix} (every estimate would fail), or score it as it is "
                 "(--units-ok).")
    if on_accepted is not None:
        on_accepted(report)
    info = {
        "path": str(path),
        "sha256": sha256_file(path),
        "rows": report.n_rows,
        "valid_rows": len(table),
        "dropped_invalid_rows": report.n_rows - len(table),
        "skip_invalid_rows": bool(skip_invalid_rows),
        "warnings": len(report.warnings),
    }
    if bop:
        from u6d_bench.evaluation.bop import dataset_rules

        bop_table = report.bop_table if report.bop_table is not None else table
        # rows with errors are dropped; the rest are scored by the BOP protocols, and
        # those the default metrics cannot score (ignored by the toolkit, or NaN, ...)
        # are counted apart
        info["dropped_invalid_rows"] = report.n_rows - len(bop_table)
        info["bop_rows"] = len(bop_table)
        info["rows_not_in_default_metrics"] = len(bop_table) - len(table)
        info["bop_mode_warnings"] = {
            q.kind: q.message for q in report.warnings}
        options.setdefault("bop_rules", dataset_rules(bundle, path))
        options.setdefault("bop_results", bop_table)
    return evaluate(bundle, table, results_info=info, **options)
