"""The notebook API: score estimates in one call.

>>> from u6d_bench import evaluate, load_bundle          # doctest: +SKIP
>>> scores = evaluate("results.csv", load_bundle("novel"))  # doctest: +SKIP
>>> scores.auc("IADD"), scores.per_object("ADD-S"), scores.to_frame()  # doctest: +SKIP

This is the one public ``evaluate``: ``evaluate(results, bundle) -> Scores``. A thin
facade over :mod:`u6d_bench.evaluation`, whose lower-level call is named differently on
purpose: ``evaluate_table(bundle, table) -> Evaluation`` (a bundle and a ResultTable, in
that order; the errors table and AUC curves too). Either one called with its arguments
swapped says so. Estimates given as a DataFrame or as
arrays are written to a temporary BOP19 file and go through the same validation as a
file, so a bad id, a non-rotation or a NaN gets the same line-numbered error as in
``u6d-validate`` (the line is the row's position + 2: line 1 is the header).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError

__all__ = ["evaluate", "load_bundle"]


def load_bundle(split_or_path: str | os.PathLike, *, data_dir: str | os.PathLike | None = None):
    """A benchmark split: a registered split name (``"novel"``) or a ``.u6d`` file.

    Parameters
    ----------
    split_or_path : str or path-like
        A name registered with ``u6d-bench register`` (looked up in ``data_dir``), or a
        path to a bundle file. An existing file, a name ending in ``.u6d`` or one with a
        folder in it is taken as a path.
    data_dir : str or path-like, optional
        Where registered bundles live (default ``$U6D_DATA`` or ``~/.u6d``).

    Returns
    -------
    Bundle
        Verified (every member's checksum).
    """
    from u6d_bench.datasets.bundle import find_bundle
    from u6d_bench.datasets.bundle import load_bundle as _load

    p = Path(split_or_path)
    if p.exists() or p.suffix == ".u6d" or len(p.parts) > 1:
        return _load(p)
    return _load(find_bundle(str(split_or_path), data_dir))


def evaluate(results, bundle, *, metrics: Sequence[str] | None = None,
             skip_invalid_rows: bool = False, ci: bool = False, ci_unit: str | None = None,
             ci_resamples: int = 1000, seed: int = 0, **options):
    """Score estimates against a split and return typed :class:`Scores`.

    Parameters
    ----------
    results : str, path-like, pandas.DataFrame, Mapping of arrays or ResultTable
        - a BOP19 result file (``.csv`` or ``.csv.gz``);
        - a DataFrame with the BOP19 columns ``scene_id, im_id, obj_id, score, R, t,
          time``: ``R`` as 9 space-separated numbers (as ``pandas.read_csv`` gives them)
          or any 9 numbers / a 3x3 array per row, ``t`` in **millimetres** likewise,
          ``time`` in seconds (optional, -1 = unknown);
        - a mapping of arrays ``scene_id, im_id, obj_id, R`` ((N, 3, 3) or (N, 9)),
          exactly one of ``t_mm`` / ``t`` (millimetres) or ``t_m`` (metres), and
          optionally ``score`` (default 1) and ``time`` (seconds);
        - a :class:`~u6d_bench.records.ResultTable` (metres).
    bundle : Bundle, str or path-like
        The split (see :func:`load_bundle`; a string is resolved the same way).
    metrics : sequence of str, optional
        Default ADD, ADD-S, IADD, ACPD.
    skip_invalid_rows : bool
        Drop invalid rows (counted in the scores' provenance) instead of refusing.
    ci, ci_unit, ci_resamples, seed
        As ``u6d-eval --ci --ci-unit --ci-resamples --seed``: 95 % bootstrap intervals
        (the same numbers), in ``scores.to_json()["confidence_intervals"]``; ``ci_unit``
        ``image``, ``scene``, ``block:N``, ``block:auto`` or ``sn``, None for the split's
        default.
    **options
        As for :func:`u6d_bench.evaluation.evaluate`: ``auc``, ``max_threshold_m``,
        ``threshold``, ``factor``, ``bop19``, ``continuous_steps``.

    Returns
    -------
    Scores
        ``scores.auc("IADD")``, ``scores.per_object("ADD-S")``, ``scores.to_frame()``,
        ``scores.to_json()`` (the ``scores.json`` dict).

    Raises
    ------
    U6DError
        Invalid estimates (the first problem, with its line or row), an unknown split.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    >>> bundle = toy_bundle()  # a 10 cm cube in 2 images
    >>> estimates = toy_estimates()  # image 0 only, 1 cm off
    >>> from u6d_bench import evaluate
    >>> arrays = {"scene_id": [0], "im_id": [0], "obj_id": [1], "R": np.eye(3)[None],
    ...           "t_mm": [[10.0, 0.0, 500.0]]}  # the estimates of image 0, 1 cm off
    >>> scores = evaluate(arrays, bundle, metrics=["ADD", "ADD-S"])
    >>> round(scores.auc("ADD"), 3), scores.counts.missing
    (44.226, 1)
    >>> scores.to_frame()[["name", "matched", "ADD AUC"]].round(2)  # doctest: +NORMALIZE_WHITESPACE
            name  matched    ADD AUC
    obj_id
    1       cube        1    44.23
    """
    from u6d_bench.evaluation.evaluate import evaluate_file
    from u6d_bench.evaluation.scores import Scores

    _refuse_swapped(results, bundle)
    if not hasattr(bundle, "gt"):
        bundle = load_bundle(bundle)
    kw = dict(options, skip_invalid_rows=skip_invalid_rows)
    if metrics is not None:
        kw["metrics"] = list(metrics)
    resampling = None
    if ci_unit is not None and not ci:
        raise U6DError("ci_unit without ci=True", hint="pass ci=True, or drop ci_unit.")
    if ci:
        from u6d_bench.evaluation.bootstrap import resampling_for

        resampling = resampling_for(bundle, ci_resamples, seed, ci_unit)

    def scored(path):
        ev = evaluate_file(path, bundle, **kw)
        if resampling is not None:
            from u6d_bench.evaluation.bootstrap import attach_intervals, resolve_block_lengths

            attach_intervals(ev, resolve_block_lengths(resampling, ev))
        return ev.scores

    if isinstance(results, (str, os.PathLike)):
        return Scores.from_json(scored(results))
    text, source = _as_csv(results)
    fd, tmp = tempfile.mkstemp(prefix="u6d-results-", suffix=".csv")
    try:
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(text)
        try:
            scores = scored(tmp)
        except U6DError as e:
            if e.path != tmp:
                raise
            row = "" if e.line is None else f" row {e.line - 2} (counted from 0)"
            hint = (e.hint or "").replace(tmp, source).split(" Run `u6d-validate")[0]
            raise U6DError(f"{source}{row}: {e.message}", obj=e.obj,
                           hint=hint or None) from None
    finally:
        Path(tmp).unlink(missing_ok=True)
    scores["results"]["path"] = source
    return Scores.from_json(scores)


_RESULT_SUFFIXES = (".csv", ".gz", ".zip", ".bz2", ".xz", ".txt")


def _looks_like_bundle(x) -> bool:
    """A loaded Bundle, or a path that names a ``.u6d`` file."""
    if hasattr(x, "gt") and hasattr(x, "objects"):
        return True
    return isinstance(x, (str, os.PathLike)) and Path(x).suffix == ".u6d"


def _looks_like_results(x) -> bool:
    """Estimates in memory, or a path that names a result file (``.csv``, ``.csv.gz``,
    or a file whose first line is the BOP19 header)."""
    from u6d_bench.records import ResultTable

    if isinstance(x, (ResultTable, Mapping)) or type(x).__name__ == "DataFrame":
        return True
    if not isinstance(x, (str, os.PathLike)):
        return False
    p = Path(x)
    if p.suffix == ".u6d":
        return False
    if p.suffix.lower() in _RESULT_SUFFIXES:
        return True
    try:
        with open(p, "rb") as f:
            head = f.read(64)
    except OSError:
        return False
    return head.lstrip(b"\xef\xbb\xbf").startswith(b"scene_id")


def _refuse_swapped(results, bundle) -> None:
    """A clear error for ``evaluate(bundle, results)``: the lower-level
    :func:`u6d_bench.evaluation.evaluate_table` takes (bundle, results), this call the
    opposite, and without this check the result file was opened as a bundle ("not a u6d
    bundle (File is not a zip file)")."""
    if _looks_like_bundle(results) and not _looks_like_bundle(bundle) and (
            _looks_like_results(bundle) or not isinstance(bundle, (str, os.PathLike))):
        raise U6DError(
            "u6d_bench.evaluate(results, bundle): the arguments are swapped (the first "
            "is a bundle, the second looks like estimates)",
            hint="call evaluate(results, bundle): the result file (or DataFrame, arrays) "
                 "first, the split second. (u6d_bench.evaluation.evaluate_table, the "
                 "lower-level call that returns the errors table, takes (bundle, table).)")
    if _looks_like_results(bundle) and not _looks_like_bundle(bundle):
        raise U6DError(
            f"u6d_bench.evaluate(results, bundle): the second argument should be the "
            f"split, got {_what(bundle)}",
            hint="if the arguments are swapped, call evaluate(results, bundle); the split "
                 "is a registered name (\"novel\"), a .u6d file or load_bundle(...).")


def _what(x) -> str:
    if isinstance(x, (str, os.PathLike)):
        return f"the result file {str(x)!r}"
    return f"estimates ({type(x).__name__})"


def _as_csv(results) -> tuple[str, str]:
    """BOP19 CSV text of in-memory estimates, and what to call their source."""
    from u6d_bench.records import ResultTable
    from u6d_bench.results import HEADER, format_rows

    if isinstance(results, ResultTable):
        return HEADER + "\n" + format_rows(results), "<ResultTable>"
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover - pandas is a core dependency
        pd = None
    if pd is not None and isinstance(results, pd.DataFrame):
        return _frame_csv(results), "<DataFrame>"
    if isinstance(results, Mapping):
        return _arrays_csv(results), "<arrays>"
    raise U6DError(
        f"cannot score a {type(results).__name__}",
        hint="give a result file path, a DataFrame with the BOP19 columns, a dict of "
             "arrays (scene_id, im_id, obj_id, R, t_mm) or a ResultTable.")


def _cell(v, n: int, col: str, row: int) -> str:
    if isinstance(v, str):
        return " ".join(v.split())
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size != n:
        raise U6DError(f"row {row}: column {col} has {a.size} numbers, expected {n}",
                       hint="R: 9 numbers row-major (or a 3x3 array); t: 3 numbers in mm.")
    return " ".join(map(repr, a.tolist()))


def _csv(ids, score, R, t_mm, time) -> str:
    """BOP19 text; R and t_mm one entry (string or numbers) per row."""
    from u6d_bench.results import HEADER

    lines = [HEADER]
    for i, ((a, b, c), s, r, t, tm) in enumerate(zip(ids, score, R, t_mm, time)):
        lines.append(f"{a},{b},{c},{s!r},{_cell(r, 9, 'R', i)},{_cell(t, 3, 't', i)},{tm!r}")
    return "\n".join(lines) + "\n"


def _frame_csv(df) -> str:
    missing = [c for c in ("scene_id", "im_id", "obj_id", "score", "R", "t")
               if c not in df.columns]
    if missing:
        raise U6DError(f"the DataFrame lacks the BOP19 column(s) {', '.join(missing)}",
                       hint="columns: scene_id, im_id, obj_id, score, R (9 numbers), "
                            "t (3 numbers, mm), time (s, optional).")
    times = df["time"].tolist() if "time" in df.columns else [-1] * len(df)
    ids = zip(df["scene_id"].tolist(), df["im_id"].tolist(), df["obj_id"].tolist())
    return _csv(ids, df["score"].tolist(), df["R"].tolist(), df["t"].tolist(), times)


def _arrays_csv(d: Mapping) -> str:
    need = [k for k in ("scene_id", "im_id", "obj_id", "R") if k not in d]
    t_keys = [k for k in ("t_mm", "t", "t_m") if k in d]
    if need or len(t_keys) != 1:
        raise U6DError(
            "arrays need scene_id, im_id, obj_id, R and exactly one of t_mm (or t, "
            f"millimetres) or t_m (metres); got {', '.join(map(str, d)) or 'nothing'}")
    ids = [np.asarray(d[k]).reshape(-1) for k in ("scene_id", "im_id", "obj_id")]
    n = len(ids[0])
    R = np.asarray(d["R"], dtype=np.float64)
    t = np.asarray(d[t_keys[0]], dtype=np.float64)
    if R.size != 9 * n or t.size != 3 * n or any(len(x) != n for x in ids):
        raise U6DError(f"arrays of different lengths: {n} ids, R {R.shape}, "
                       f"{t_keys[0]} {t.shape}", hint="R: (N, 3, 3) or (N, 9); t: (N, 3).")
    score = np.asarray(d.get("score", np.ones(n)), dtype=np.float64).reshape(-1)
    time = np.asarray(d.get("time", np.full(n, -1.0)), dtype=np.float64).reshape(-1)
    if len(score) != n or len(time) != n:
        raise U6DError(f"score and time need {n} values, got {len(score)} and {len(time)}")
    t_mm = t.reshape(n, 3) * (1000.0 if t_keys[0] == "t_m" else 1.0)
    # ids as written (a non-integer id is then refused by the validator, with its row)
    id_rows = zip(*(x.tolist() for x in ids))
    return _csv(id_rows, score.tolist(), R.reshape(n, 9), t_mm, time.tolist())
