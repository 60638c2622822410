"""Checks of a result file: every problem with its line, the value and the fix.

Errors refuse the file (``u6d-validate`` exits 1, ``u6d-eval`` will not score it unless
told to drop the bad rows); warnings are reported and accepted. The checks are
vectorised over all rows; only the rows they flag become :class:`Problem` objects.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from u6d_bench.geometry.transforms import (
    ROTATION_MAX_DEVIATION,
    ROTATION_ROUNDING_TOL,
    orthonormality_error,
    orthonormalize,
    read_rotation_rule,
    rotation_deviation,
)
from u6d_bench.keys import key_codes
from u6d_bench.records import ResultTable
from u6d_bench.results.parse import HEADER, Parsed, parse_file
from u6d_bench.results.problems import ERROR, WARNING, Problem, ValidationReport, shorten

#: R is refused beyond this ``max |R^T R - I|`` (and with det <= 0); the rule and its
#: warning threshold live in :mod:`u6d_bench.geometry.transforms`.
ROTATION_TOL = ROTATION_MAX_DEVIATION
#: Translations (mm) all below this look like metres.
METRES_MAX_MM = 5.0
#: ...when the split's objects are typically at least this far away (mm).
METRES_MIN_GT_MM = 50.0
#: Times of one image may differ by this much (seconds; BOP's own tolerance).
TIME_TOL = 1e-3
_MAX_ID = 2**53


def rotation_checks(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``max |R^T R - I|`` and ``det R`` of (n, 3, 3) matrices
    (:func:`~u6d_bench.geometry.transforms.rotation_deviation`)."""
    return rotation_deviation(R)


def _fmt(v: np.ndarray) -> str:
    return shorten(" ".join(f"{x:.6g}" for x in np.ravel(v)))


def _key_codes(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Codes 0..m-1 of the rows of two int arrays (n, k) such that equal rows share one.

    Packed into one int64 per row (:func:`u6d_bench.keys.key_codes`), far faster than
    sorting rows.
    """
    code_a, code_b = key_codes(a, b)
    return code_a, code_b


def _duplicates(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``x`` (n, k) float equal to an earlier row: (dup mask, index of the first)."""
    n = len(x)
    bits = np.ascontiguousarray(x + 0.0).view(np.uint64)  # + 0.0: -0.0 == 0.0
    h = np.zeros(n, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for j in range(x.shape[1]):
            h = (h ^ bits[:, j]) * np.uint64(0x100000001B3)
            h ^= h >> np.uint64(29)
    order = np.argsort(h, kind="stable")
    hs = h[order]
    same = np.flatnonzero(hs[1:] == hs[:-1]) + 1  # candidates, confirmed exactly below
    dup = np.zeros(n, dtype=bool)
    first = np.arange(n)
    if len(same) == 0:
        return dup, first
    run_start = np.maximum.accumulate(np.where(np.r_[True, hs[1:] != hs[:-1]], np.arange(n), 0))
    for pos in same:
        i, j = order[run_start[pos]], order[pos]
        if np.array_equal(x[i], x[j]):
            dup[j] = True
            first[j] = i
    return dup, first


def _rows(problems, mask, line, column, values, message, fix, kind, severity=ERROR):
    """Add one Problem per flagged row; ``message`` may be a callable of the row index."""
    for i in np.flatnonzero(mask):
        msg = message(i) if callable(message) else message
        problems.append(
            Problem(int(line[i]), column, _fmt(values[i]), msg, fix, severity, kind)
        )


def check_rows(parsed: Parsed, bundle=None) -> tuple[np.ndarray, list[Problem], bool]:
    """Value checks of parsed rows.

    Returns
    -------
    valid : (n,) bool
        Rows without an error.
    problems : list[Problem]
    fatal : bool
        An error of the whole file (t in metres).
    """
    v, line = parsed.values, parsed.line
    n = len(line)
    p: list[Problem] = []
    valid = np.ones(n, dtype=bool)
    ids = {}
    for c in ("scene_id", "im_id", "obj_id"):
        x = v[c]
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(x) | (x < 0) | (x != np.round(x)) | (np.abs(x) > _MAX_ID)
        _rows(p, bad, line, c, x, f"{c} must be a non-negative integer",
              f"write the dataset's integer {c}.", "id")
        valid &= ~bad
        ids[c] = np.where(bad, -1, np.nan_to_num(x)).astype(np.int64)
    score = v["score"]
    bad = ~np.isfinite(score)
    _rows(p, bad, line, "score", score, "score is NaN or infinite",
          "write a finite confidence (higher = more confident).", "score")
    valid &= ~bad
    with np.errstate(invalid="ignore"):
        neg = score < 0
    _rows(p, neg, line, "score", score, "negative score (accepted: scores only rank "
          "estimates, as in BOP)", "use a non-negative confidence if this was not meant.",
          "score_negative", WARNING)
    R = v["R"].reshape(-1, 3, 3)
    finR = np.isfinite(R).all(axis=(1, 2))
    _rows(p, ~finR, line, "R", v["R"], "R contains NaN or inf",
          "write a finite rotation for every row; drop rows without an estimate.",
          "not_finite")
    Rz = np.where(finR[:, None, None], R, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        err, det = rotation_checks(Rz)
    refused, warned = read_rotation_rule(err, det)
    not_rot = finR & refused & (err > ROTATION_TOL)
    _rows(p, not_rot, line, "R", v["R"],
          lambda i: f"R is not a rotation: |R^T R - I| reaches {err[i]:.3g} "
          f"(at most {ROTATION_TOL:g} is read as a rounded rotation)",
          "write the 3x3 rotation row-major; orthonormalise it (SVD: U V^T) before writing.",
          "not_rotation")
    refl = finR & refused & ~not_rot
    _rows(p, refl, line, "R", v["R"],
          lambda i: f"R has determinant {det[i]:+.3g}: a reflection, not a rotation",
          "fix the handedness (det must be +1); check for a transposed or mirrored axis.",
          "reflection")
    _rows(p, finR & warned, line, "R", v["R"],
          lambda i: f"R is off orthonormal by {err[i]:.2g} (|R^T R - I|; rounding stays "
          f"below {ROTATION_ROUNDING_TOL:g}): scored as the nearest rotation (SVD)",
          "write rotations with more digits, or orthonormalise them before writing.",
          "rotation_projected", WARNING)
    valid &= finR & ~not_rot & ~refl
    t = v["t"]
    bad = ~np.isfinite(t).all(axis=1)
    _rows(p, bad, line, "t", t, "t contains NaN or inf",
          "write a finite translation in mm; drop rows without an estimate.", "not_finite")
    valid &= ~bad
    tm = v["time"]
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(tm) | ((tm < 0) & (tm != -1))
    _rows(p, bad, line, "time", tm, "time must be seconds >= 0, or -1 if unknown",
          "write the image's processing time in seconds, or -1.", "time")
    valid &= ~bad

    # Whole-table checks on the rows that are valid so far.
    keys = np.stack([ids["scene_id"], ids["im_id"], ids["obj_id"]], axis=1)
    vi = np.flatnonzero(valid)
    if len(vi):
        pose = np.concatenate([keys[vi].astype(np.float64), R[vi].reshape(-1, 9), t[vi]], 1)
        dup, first = _duplicates(pose)
        if dup.any():
            dmask = np.zeros(n, dtype=bool)
            dmask[vi[dup]] = True
            first_line = np.zeros(n, dtype=np.int64)
            first_line[vi] = line[vi][first]
            _rows(p, dmask, line, "", keys,
                  lambda i: f"duplicate row: same ids and pose as line {first_line[i]}",
                  "remove the repeated row (each estimate once).", "duplicate")
            valid &= ~dmask
    vi = np.flatnonzero(valid)
    if len(vi):
        img, _ = _key_codes(keys[vi, :2], keys[:0, :2])
        # First row of each image (file order) sets the image's time.
        _, first_idx = np.unique(img, return_index=True)
        ref = np.empty(img.max() + 1)
        ref_line = np.empty(img.max() + 1, dtype=np.int64)
        ref[img[first_idx]] = tm[vi][first_idx]
        ref_line[img[first_idx]] = line[vi][first_idx]
        diff = np.zeros(n, dtype=bool)
        diff[vi] = np.abs(tm[vi] - ref[img]) > TIME_TOL
        if diff.any():
            rmap = np.zeros(n, dtype=np.int64)
            rmap[vi] = img
            _rows(p, diff, line, "time", tm,
                  lambda i: f"time differs within one image: line {ref_line[rmap[i]]} of the "
                  f"same image (scene {keys[i, 0]}, image {keys[i, 1]}) says "
                  f"{ref[rmap[i]]:g}",
                  "write the image's total time on every row of that image (BOP requires it).",
                  "time_differs")
            valid &= ~diff

    fatal = False
    vi = np.flatnonzero(valid)
    if len(vi):
        tmax = float(np.abs(t[vi]).max())
        far = True
        if bundle is not None and len(bundle.gt):
            far = float(np.median(np.linalg.norm(bundle.gt.t_m, axis=1))) * 1000 > (
                METRES_MIN_GT_MM
            )
        if tmax < METRES_MAX_MM and far:
            fatal = True
            p.append(Problem(
                int(line[vi[0]]), "t", _fmt(t[vi[0]]),
                f"every translation is below {METRES_MAX_MM:g} (largest |t| = {tmax:.3g}): "
                "t looks like metres, but the format wants millimetres",
                "multiply t by 1000 (BOP's result format: t in mm).", ERROR, "t_metres"))
        elif far:
            tiny = np.zeros(n, dtype=bool)
            tiny[vi] = np.abs(t[vi]).max(axis=1) < METRES_MAX_MM
            _rows(p, tiny, line, "t", t,
                  f"translation below {METRES_MAX_MM:g} mm: the object would touch the "
                  "camera (metres on this row?)",
                  "write t in millimetres like the other rows.", "t_tiny", WARNING)
        if not fatal:
            from u6d_bench.results.units import KIND, check_t_units

            found = check_t_units(t[vi], bundle)
            if found is not None:
                p.append(Problem(int(line[vi[0]]), "t", f"median |t| {found[2]:.4g}",
                                 found[0], found[1], WARNING, KIND))
    if bundle is not None and n:
        img_keys = np.stack([bundle.images.scene_id, bundle.images.im_id], 1).astype(np.int64)
        a, b = _key_codes(keys[:, :2], img_keys)
        known_img = np.isin(a, b)
        bad = valid & ~known_img
        split = bundle.split
        _rows(p, bad, line, "im_id", keys[:, :2],
              lambda i: f"image scene_id={keys[i, 0]} im_id={keys[i, 1]} is not in split "
              f"{split!r}", "check the ids against the split (u6d-bench info) and the "
              "camera; GraspNet ids are scene number and frame 0-255.", "unknown_image")
        valid &= ~bad
        objs = np.array(sorted(int(k) for k in bundle.objects), dtype=np.int64)
        bad = valid & ~np.isin(keys[:, 2], objs)
        _rows(p, bad, line, "obj_id", keys[:, 2],
              lambda i: f"object {keys[i, 2]} is not in split {split!r}",
              f"use the dataset's own object ids ({_id_list(objs)}).", "unknown_object")
        valid &= ~bad
        gk = np.stack([bundle.gt.scene_id, bundle.gt.im_id, bundle.gt.obj_id], 1)
        a, b = _key_codes(keys, gk.astype(np.int64))
        # a bundle without GT (the leaderboard's view of a hidden-GT split) says nothing
        # about which objects an image holds
        absent = valid & ~np.isin(a, b) & (len(bundle.gt) > 0)
        _rows(p, absent, line, "obj_id", keys,
              lambda i: f"object {keys[i, 2]} is not in image (scene {keys[i, 0]}, image "
              f"{keys[i, 1]}) of this split: the estimate will count as extra",
              "estimate only the objects listed for each image.", "object_not_in_image",
              WARNING)
    parsed.rotation_error = err
    return valid, p, fatal


def _id_list(ids: np.ndarray) -> str:
    s = ", ".join(str(i) for i in ids[:12])
    return s + (", ..." if len(ids) > 12 else "")


def table_of(parsed: Parsed, rows: np.ndarray) -> ResultTable:
    """The ResultTable (metres, near-rotations re-orthonormalised) of the selected rows."""
    v = parsed.values
    R = v["R"][rows].reshape(-1, 3, 3)
    R_raw = R.copy()  # the BOP modes use the file's matrices, as the toolkit does
    if len(R):
        err = parsed.rotation_error
        err = orthonormality_error(R) if err is None else err[rows]
        off = err > 1e-12
        if off.any():  # BOP's 6-decimal rounding: use the nearest rotation
            R[off] = orthonormalize(R[off])
    return ResultTable(
        scene_id=v["scene_id"][rows].astype(np.int64),
        im_id=v["im_id"][rows].astype(np.int64),
        obj_id=v["obj_id"][rows].astype(np.int64),
        score=v["score"][rows].astype(np.float64),
        R=R,
        t_m=v["t"][rows] / 1000.0,
        time_s=v["time"][rows].astype(np.float64),
        line=parsed.line[rows].astype(np.int64),
        R_raw=R_raw,
        t_mm=np.asarray(v["t"][rows], dtype=np.float64),
    )


def validate_file(path: str | Path, *, bundle=None) -> ValidationReport:
    """Check a result file (``.csv`` or ``.csv.gz``) and parse its valid rows.

    Parameters
    ----------
    path : str or Path
        The BOP19 result file: ``scene_id,im_id,obj_id,score,R,t,time``, t in mm.
    bundle : Bundle, optional
        With it, ids are checked against the split (unknown image or object: error;
        object not in that image: warning) and the metres check knows the GT depths.

    Returns
    -------
    ValidationReport
        ``.ok`` is False if any error was found; ``.table`` holds the rows without
        errors (None for a fatal, whole-file error).

    Raises
    ------
    U6DError
        Only if the file cannot be read at all (missing, a folder, no permission).
    """
    path = Path(path)
    parsed = parse_file(path)
    report = ValidationReport(path=path, n_rows=parsed.n_rows)
    problems = list(parsed.problems)
    fatal = parsed.fatal
    if not fatal:
        valid, more, fatal = check_rows(parsed, bundle)
        problems += more
        if not fatal:
            report.table = table_of(parsed, np.flatnonzero(valid))
    report.fatal = fatal
    problems.sort(key=lambda q: q.line)
    report.errors = [q for q in problems if q.severity == ERROR]
    report.warnings = [q for q in problems if q.severity == WARNING]
    return report


__all__ = ["HEADER", "ROTATION_TOL", "validate_file", "check_rows", "table_of"]
