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
from u6d_bench.results.problems import (
    ERROR,
    WARNING,
    Problem,
    ProblemList,
    ValidationReport,
    shorten,
)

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
#: Rows re-orthonormalised at a time (bounds the SVD's temporary arrays).
_BLOCK = 1 << 16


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


def _duplicates(blocks, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows equal to an earlier row: (dup mask, index of the first), both over ``rows``.

    ``blocks``: an (n, k) array or a list of arrays (n, k_i) side by side (ids, R, t),
    read at ``rows`` (default all). They are hashed one column at a time, so no (m, k)
    copy of the rows is made (a 10^7-row file: 1.2 GB saved); equal hashes are
    confirmed exactly.
    """
    if isinstance(blocks, np.ndarray):
        blocks = [blocks]
    blocks = [b.reshape(len(b), -1) for b in blocks]
    take = np.arange(len(blocks[0])) if rows is None else np.asarray(rows)
    n = len(take)
    h = np.zeros(n, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for b in blocks:
            for j in range(b.shape[1]):
                col = b[take, j].astype(np.float64) + 0.0  # + 0.0: -0.0 == 0.0
                h = (h ^ col.view(np.uint64)) * np.uint64(0x100000001B3)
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
        if all(np.array_equal(b[take[i]].astype(np.float64), b[take[j]].astype(np.float64))
               for b in blocks):
            dup[j] = True
            first[j] = i
    return dup, first


def _rows(problems, mask, line, column, values, message, fix, kind, severity=ERROR):
    """Add one Problem per flagged row; ``message`` may be a callable of the row index.
    Where ``problems`` keeps only the first findings of a kind (:class:`ProblemList`),
    the other rows are only counted (no Problem is made for them)."""
    flagged = np.flatnonzero(mask)
    room = problems.room(severity, kind) if isinstance(problems, ProblemList) else None
    if room is not None and len(flagged) > room:
        problems.omit(severity, kind, len(flagged) - room)
        flagged = flagged[:room]
    for i in flagged:
        msg = message(i) if callable(message) else message
        problems.append(
            Problem(int(line[i]), column, _fmt(values[i]), msg, fix, severity, kind)
        )


def check_rows(parsed: Parsed, bundle=None, *, bop: bool = False
               ) -> tuple[np.ndarray, list[Problem], bool]:
    """Value checks of parsed rows.

    Parameters
    ----------
    parsed : Parsed
    bundle : Bundle, optional
        The split (ids, GT distances).
    bop : bool
        The BOP modes' rules (``--bop19``/``--bop24``): what the toolkit's scripts score
        is not an error but a warning, one per kind with its count; those rows stay in
        ``parsed.toolkit_rows`` (what the BOP protocols score, as the toolkit) and are
        left out of the default metrics (``valid``).

    Returns
    -------
    valid : (n,) bool
        Rows without an error (the rows the default metrics score).
    problems : list[Problem]
    fatal : bool
        An error of the whole file (t in metres).
    """
    v, line = parsed.values, parsed.line
    n = len(line)
    # the BOP modes read every finding's line (which rows the toolkit scores) and then
    # say one per kind: they keep them all
    p: list[Problem] = ProblemList(None if bop else parsed.max_per_kind)
    valid = np.ones(n, dtype=bool)
    ids = {}
    id_bad = np.zeros(n, dtype=bool)
    for c in ("scene_id", "im_id", "obj_id"):
        x = v[c]
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(x) | (x < 0) | (x != np.round(x)) | (np.abs(x) > _MAX_ID)
        _rows(p, bad, line, c, x, f"{c} must be a non-negative integer",
              f"write the dataset's integer {c}.", "id")
        valid &= ~bad
        id_bad |= bad
        ids[c] = np.where(bad, -1, np.nan_to_num(x)).astype(np.int64)
    score = v["score"]
    bad = ~np.isfinite(score)
    if bop:
        # +-inf ranks as the toolkit's sorted() ranks it. NaN compares False with
        # everything: the toolkit's order then follows Python's sort (timsort) on its lists,
        # which the BOP modes replay stage by stage (u6d_bench.evaluation.toolkit_sort).
        nan = np.isnan(score)
        _rows(p, nan, line, "score", score, "score is NaN",
              "write a finite score (-1 for a placeholder row); the BOP modes order NaN "
              "scores as the toolkit's Python sort does, the default metrics leave them out.",
              "score_nan")
        bad &= ~nan
        valid &= ~nan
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
    Rz = R if finR.all() else np.where(finR[:, None, None], R, 0.0)  # no copy if finite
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
    if not bop:  # the toolkit reads any negative time as unknown: so do the BOP modes
        valid &= ~bad

    # Whole-table checks on the rows that are valid so far.
    keys = np.stack([ids["scene_id"], ids["im_id"], ids["obj_id"]], axis=1)
    vi = np.flatnonzero(valid)
    if len(vi):
        dup, first = _duplicates([keys, R.reshape(n, 9), t], vi)
        if dup.any():
            dmask = np.zeros(n, dtype=bool)
            dmask[vi[dup]] = True
            first_line = np.zeros(n, dtype=np.int64)
            first_line[vi] = line[vi][first]
            _rows(p, dmask, line, "", keys,
                  lambda i: f"duplicate row: same ids and pose as line {first_line[i]}",
                  "remove the repeated row (each estimate once).", "duplicate")
            valid &= ~dmask
    toolkit_ok = ~id_bad
    if bop:
        # check_consistent_timings: negative times are skipped, the first non-negative
        # time of an image is its reference.
        valid &= ~_time_differs(p, keys, tm, line, toolkit_ok & (tm >= 0), "")
        _time_mixed(p, keys, tm, line, toolkit_ok)
    vi = np.flatnonzero(valid) if not bop else np.zeros(0, np.int64)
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
        if tmax < METRES_MAX_MM and far and bop:
            from u6d_bench.results.units import KIND

            # The toolkit scores it (about 0): the units refusal, which --units-ok lifts.
            p.append(Problem(
                int(line[vi[0]]), "t", _fmt(t[vi[0]]),
                f"every translation is below {METRES_MAX_MM:g} (largest |t| = {tmax:.3g}): "
                "t looks like metres, but the format wants millimetres; scored as it is, "
                "every estimate would fail",
                "multiply t by 1000 (BOP's result format: t in mm); to score it as it is, "
                "as the toolkit does, pass --units-ok to u6d-eval", WARNING, KIND))
        elif tmax < METRES_MAX_MM and far:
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
        if not fatal and not any(q.kind == "t_units" for q in p):
            from u6d_bench.results.units import KIND, check_t_units

            found = check_t_units(t[vi], bundle)
            if found is not None:
                p.append(Problem(int(line[vi[0]]), "t", f"median |t| {found[2]:.4g}",
                                 found[0], found[1], WARNING, KIND))
    if bundle is not None and n:
        valid = _split_checks(p, bundle, keys, line, valid, toolkit_ok, bop)
    if bop:
        toolkit_ok &= ~_error_lines(p, line)
        parsed.toolkit_rows = toolkit_ok
        p = _collapse_for_bop(p, valid, toolkit_ok, line)
    parsed.rotation_error = err
    return valid, p, fatal


#: Row errors of the default rules that the toolkit's scripts score (the BOP modes say
#: them as one warning per kind and leave those rows out of the default metrics only).
TOOLKIT_SCORES = {
    "score": "infinite scores",
    "score_nan": "NaN scores (ranked as Python's sort ranks them in the toolkit, stage by stage)",
    "not_finite": "NaN or inf in R or t",
    "not_rotation": "R not a rotation (all-zero or badly scaled placeholders?)",
    "reflection": "R a reflection (det < 0)",
    "duplicate": "exact duplicate rows (the toolkit scores every copy)",
    "time": "times other than seconds >= 0 or -1 (a negative one is read as unknown)",
}
#: How many ids or lines a collapsed finding names.
FIRST_SHOWN = 3


def _time_differs(p, keys, tm, line, rows, _unused="") -> np.ndarray:
    """check_consistent_timings on ``rows``: times of one image within TIME_TOL of the
    image's first time (in file order); one error per differing row."""
    n = len(line)
    diff = np.zeros(n, dtype=bool)
    vi = np.flatnonzero(rows)
    if not len(vi):
        return diff
    img, _ = _key_codes(keys[vi, :2], keys[:0, :2])
    _, first_idx = np.unique(img, return_index=True)
    ref = np.empty(img.max() + 1)
    ref_line = np.empty(img.max() + 1, dtype=np.int64)
    ref[img[first_idx]] = tm[vi][first_idx]
    ref_line[img[first_idx]] = line[vi][first_idx]
    diff[vi] = np.abs(tm[vi] - ref[img]) > TIME_TOL
    rmap = np.zeros(n, dtype=np.int64)
    rmap[vi] = img
    _rows(p, diff, line, "time", tm,
          lambda i: f"time differs within one image: line {ref_line[rmap[i]]} of the "
          f"same image (scene {keys[i, 0]}, image {keys[i, 1]}) says {ref[rmap[i]]:g} "
          "(the toolkit's check_consistent_timings refuses the file)",
          "write the image's total time on every row of that image (BOP requires it).",
          "time_differs")
    return diff


def _time_mixed(p, keys, tm, line, rows) -> None:
    """One warning per image whose rows mix a negative (unknown) time with real ones."""
    vi = np.flatnonzero(rows & np.isfinite(tm))
    if not len(vi):
        return
    img, _ = _key_codes(keys[vi, :2], keys[:0, :2])
    neg = np.bincount(img, weights=(tm[vi] < 0), minlength=img.max() + 1)
    pos = np.bincount(img, weights=(tm[vi] >= 0), minlength=img.max() + 1)
    mixed = (neg > 0) & (pos > 0)
    for code in np.flatnonzero(mixed):
        i = vi[np.flatnonzero((img == code) & (tm[vi] < 0))[0]]
        p.append(Problem(
            int(line[i]), "time", f"{tm[i]:g}",
            f"image (scene {keys[i, 0]}, image {keys[i, 1]}) mixes an unknown (negative) "
            "time with real times: the file's average time per image is then unknown "
            "(-1), as in the toolkit (one negative time anywhere makes it so)",
            "write the image's time on every row of it, or -1 on all.", WARNING,
            "time_mixed"))


def _id_scheme(bundle) -> str:
    """The split's own id scheme, for hints."""
    source = str((getattr(bundle, "manifest", None) or {}).get("source") or "")
    if source == "graspnet":
        return "GraspNet ids are scene number (e.g. 160-189 for novel) and frame 0-255"
    if source in ("bop", "synthetic"):
        return ("BOP ids: scene_id = the scene folder's number (test/000002 -> 2), im_id = "
                "the image's key in scene_gt.json, obj_id = the model's number "
                "(obj_000005.ply -> 5)")
    if source == "ycbv":
        return "YCB-Video ids are the video number (e.g. 48-59) and the frame number"
    return "the ids are the dataset's own"


def _some(pairs: np.ndarray) -> str:
    """The first few distinct id tuples of ``pairs`` (m, k), for messages."""
    uniq = []
    for row in pairs.tolist():
        if row not in uniq:
            uniq.append(row)
        if len(uniq) == FIRST_SHOWN:
            break
    return ", ".join("(" + ", ".join(str(x) for x in r) + ")" for r in uniq)


def _ranges(ids) -> str:
    ids = sorted({int(i) for i in ids})
    out, start = [], None
    for k, i in enumerate(ids):
        if start is None:
            start = i
        if k + 1 == len(ids) or ids[k + 1] != i + 1:
            out.append(str(start) if start == i else f"{start}-{i}")
            start = None
    return ", ".join(out[:6]) + (", ..." if len(out) > 6 else "")


def _split_checks(p, bundle, keys, line, valid, toolkit_ok, bop: bool) -> np.ndarray:
    """Ids against the split: one finding per kind (not one per row); returns ``valid``."""
    split = bundle.split
    img_keys = np.stack([bundle.images.scene_id, bundle.images.im_id], 1).astype(np.int64)
    a, b = _key_codes(keys[:, :2], img_keys)
    known_img = np.isin(a, b)
    rows = (toolkit_ok if bop else valid).copy()
    scheme = _id_scheme(bundle)
    if rows.any() and not (rows & known_img).any():
        first = int(np.flatnonzero(rows)[0])
        p.append(Problem(
            int(line[first]), "scene_id", _some(keys[rows, :2]),
            f"this file is not for split {split!r}: none of its {int(rows.sum())} rows is for "
            f"an image of the split (the file's scenes: {_ranges(keys[rows, 0])}; the "
            f"split's: {_ranges(img_keys[:, 0])})",
            f"score it against the split it was made for (--split NAME or --bundle FILE); "
            f"{scheme}", ERROR, "wrong_split"))
        return valid & ~rows
    out = rows & ~known_img
    k = int(out.sum())
    if k:
        first = int(np.flatnonzero(out)[0])
        if bop:
            p.append(Problem(
                int(line[first]), "im_id", _some(keys[out, :2]),
                f"{k} rows are for images outside the split's targets (ignored, as the "
                f"toolkit does): first (scene_id, im_id) {_some(keys[out, :2])}", "",
                WARNING, "unknown_image"))
        else:
            what = (f"image scene_id={keys[first, 0]} im_id={keys[first, 1]} is not in split "
                    f"{split!r}" if k == 1 else
                    f"{k} rows are for images outside the split's targets: first (scene_id, "
                    f"im_id) {_some(keys[out, :2])}")
            p.append(Problem(
                int(line[first]), "im_id", _some(keys[out, :2]), what,
                f"pass --skip-invalid-rows or --bop19 (the BOP toolkit ignores such rows); "
                f"check the ids and the camera otherwise: {scheme}.", ERROR, "unknown_image"))
        valid = valid & ~out
        rows &= ~out
    objs = np.array(sorted(int(o) for o in bundle.objects), dtype=np.int64)
    out = rows & ~np.isin(keys[:, 2], objs)
    k = int(out.sum())
    if k:
        first = int(np.flatnonzero(out)[0])
        who = _some(keys[out, 2:3])
        if bop:
            p.append(Problem(int(line[first]), "obj_id", who,
                             f"{k} rows are for objects not in split {split!r} (ignored, as "
                             f"the toolkit does): first obj_id {who}", "", WARNING,
                             "unknown_object"))
        else:
            what = (f"object {keys[first, 2]} is not in split {split!r}" if k == 1 else
                    f"{k} rows are for objects not in split {split!r}: first obj_id {who}")
            p.append(Problem(int(line[first]), "obj_id", who, what,
                             f"use the dataset's own object ids ({_id_list(objs)}); or pass "
                             "--skip-invalid-rows or --bop19 (the BOP toolkit ignores such "
                             "rows).", ERROR, "unknown_object"))
        valid = valid & ~out
    _absent_objects(p, bundle, keys, line, valid)
    return valid


def _absent_objects(p, bundle, keys, line, valid) -> None:
    """Estimates of an object without a scored GT instance in that image (warnings)."""
    if not len(bundle.gt):  # a bundle without GT (a hidden split's upload check) knows
        return  # nothing of which objects an image holds
    gk = np.stack([bundle.gt.scene_id, bundle.gt.im_id, bundle.gt.obj_id], 1)
    a, b = _key_codes(keys, gk.astype(np.int64))
    absent = valid & ~np.isin(a, b)
    if not absent.any():
        return
    tables = getattr(bundle, "bop", None)
    in_raw = np.zeros(len(keys), dtype=bool)
    if tables is not None and len(tables.gt["obj_id"]):
        rk = np.stack([tables.gt["scene_id"], tables.gt["im_id"], tables.gt["obj_id"]], 1)
        a2, b2 = _key_codes(keys, np.asarray(rk, np.int64))
        in_raw = np.isin(a2, b2)
    _rows(p, absent & ~in_raw, line, "obj_id", keys,
          lambda i: f"object {keys[i, 2]} is not in image (scene {keys[i, 0]}, image "
          f"{keys[i, 1]}) of this split: the estimate will count as extra",
          "estimate only the objects listed for each image.", "object_not_in_image",
          WARNING)
    _rows(p, absent & in_raw, line, "obj_id", keys,
          lambda i: f"object {keys[i, 2]} is in image (scene {keys[i, 0]}, image "
          f"{keys[i, 1]}) but not a scored GT instance of the split (not a target: e.g. "
          "under 10 % visible): the default metrics count the estimate as extra, BOP19 "
          "ignores it, BOP24 matches it to that GT and ignores the match",
          "nothing to fix if the object is there; estimates of targets only are scored.",
          "object_not_target", WARNING)


def _error_lines(p, line) -> np.ndarray:
    """Rows with an error the BOP modes keep as an error (the toolkit refuses it too)."""
    bad = {q.line for q in p if q.severity == ERROR and q.kind not in TOOLKIT_SCORES}
    return np.isin(line, np.fromiter(bad, dtype=np.int64, count=len(bad)))


def _collapse_for_bop(p, valid, toolkit_ok, line) -> list[Problem]:
    """The BOP modes' findings: one line per kind with its count.

    Row errors of :data:`TOOLKIT_SCORES` become warnings (the toolkit scores those rows;
    the BOP modes do too, the default metrics leave them out); every row-level kind with
    several findings is said once, with its count and first lines.
    """
    out: list[Problem] = []
    groups: dict[tuple[str, str], list[Problem]] = {}
    for q in p:
        if q.severity == ERROR and q.kind in TOOLKIT_SCORES:
            groups.setdefault(("tk", q.kind), []).append(q)
        elif q.kind and q.line > 0 and q.kind not in ("t_units", "unknown_image",
                                                      "unknown_object", "wrong_split"):
            groups.setdefault((q.severity, q.kind), []).append(q)
        else:
            out.append(q)
    for (sev, kind), qs in groups.items():
        first = qs[0]
        lines = ", ".join(str(q.line) for q in qs[:FIRST_SHOWN])
        if sev == "tk":
            n_default = int((~valid & toolkit_ok & np.isin(line, [q.line for q in qs])).sum())
            left = (f"; left out of the default metrics ({n_default} rows)" if n_default
                    else "; kept in the default metrics")
            out.append(Problem(
                first.line, first.column, first.value,
                f"{len(qs)} rows with {TOOLKIT_SCORES[kind]}: scored by the BOP modes as "
                f"the toolkit does{left} (first: line {lines}; e.g. {first.message})",
                first.fix, WARNING, kind))
        elif len(qs) == 1:
            out.append(first)
        else:
            out.append(Problem(first.line, first.column, first.value,
                               f"{len(qs)} rows of this kind; first: {first.message} "
                               f"(lines {lines}, ...)",
                               first.fix, first.severity, kind))
    return out


def _with_suggestions(q: Problem, parsed: Parsed, suggest) -> Problem:
    """A wrong-split finding with the registered splits that hold the file's images."""
    if q.kind != "wrong_split":
        return q
    v = parsed.values
    ok = np.isfinite(v["scene_id"]) & np.isfinite(v["im_id"])
    keys = np.stack([v["scene_id"][ok], v["im_id"][ok]], 1).astype(np.int64)
    names = list(suggest(keys))
    where = (f"it may be for {', '.join(repr(x) for x in names)} (registered splits holding "
             "its images)" if names else "no registered split holds its images")
    return Problem(q.line, q.column, q.value, f"{q.message}; {where}", q.fix, q.severity, q.kind)


def _id_list(ids: np.ndarray) -> str:
    s = ", ".join(str(i) for i in ids[:12])
    return s + (", ..." if len(ids) > 12 else "")


def table_of(parsed: Parsed, rows: np.ndarray, *, project: bool = True) -> ResultTable:
    """The ResultTable (metres, near-rotations re-orthonormalised) of the selected rows.

    ``project=False``: ``R`` is the file's matrices too (the BOP modes' table, whose rows
    may hold NaN, all-zero or reflected matrices that no projection can repair).
    """
    v = parsed.values
    R = v["R"][rows].reshape(-1, 3, 3)
    R_raw = R.copy()  # the BOP modes use the file's matrices, as the toolkit does
    if len(R) and project:
        err = parsed.rotation_error
        err = orthonormality_error(R) if err is None else err[rows]
        off = err > 1e-12
        off = np.flatnonzero(off)  # BOP's 6-decimal rounding: use the nearest rotation,
        for k in range(0, len(off), _BLOCK):  # in blocks: the SVD's temporaries stay small
            R[off[k:k + _BLOCK]] = orthonormalize(R[off[k:k + _BLOCK]])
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


def validate_file(path: str | Path, *, bundle=None, bop: bool = False,
                  suggest_splits=None, max_problems: int | None = None,
                  deadline: float | None = None) -> ValidationReport:
    """Check a result file (``.csv`` or ``.csv.gz``) and parse its valid rows.

    Parameters
    ----------
    path : str or Path
        The BOP19 result file: ``scene_id,im_id,obj_id,score,R,t,time``, t in mm.
    bundle : Bundle, optional
        With it, ids are checked against the split (unknown image or object: error;
        object not in that image: warning) and the metres check knows the GT depths.
    bop : bool
        The BOP modes' rules (``--bop19``/``--bop24``, ``u6d-validate --bop``): the file
        is read as the toolkit's scripts read it; what they score is scored (a warning
        per kind, with its count), what they would reject is a warning too
        (:mod:`u6d_bench.results.toolkit_rules`); ``.bop_table`` holds the rows the BOP
        protocols score, ``.table`` those of the default metrics.
    suggest_splits : callable, optional
        ``(image_keys (n, 2) int) -> list of split names`` that hold those images: named
        in the fix of a file that is not for the given split.
    max_problems : int, optional
        List only the first ``max_problems`` errors and the first ``max_problems``
        warnings (by line); the others are counted in ``report.omitted``, and no Problem
        is ever made for them, so memory does not grow with the number of bad lines.
        None (the default) lists every finding.
    deadline : float, optional
        ``time.monotonic()`` past which the line-by-line checks stop with a fatal
        ``deadline`` error naming the line reached.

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
    from collections import Counter

    if max_problems is not None:
        max_problems = max(1, int(max_problems))
    path = Path(path)
    parsed = parse_file(path, bop=bop, max_problems=max_problems, deadline=deadline)
    report = ValidationReport(path=path, n_rows=parsed.n_rows)
    problems = list(parsed.problems)
    omitted: Counter = Counter(getattr(parsed.problems, "omitted", {}))
    fatal = parsed.fatal
    if not fatal:
        valid, more, fatal = check_rows(parsed, bundle, bop=bop)
        omitted.update(getattr(more, "omitted", {}))
        if suggest_splits is not None:
            more = [_with_suggestions(q, parsed, suggest_splits) for q in more]
        problems += more
        if not fatal:
            report.table = table_of(parsed, np.flatnonzero(valid))
            if bop and parsed.toolkit_rows is not None:
                report.bop_table = table_of(parsed, np.flatnonzero(parsed.toolkit_rows),
                                            project=False)
            parsed.values.clear()  # the tables hold the rows: the file's numbers go
            from u6d_bench.results.conventions import pose_convention_problems

            # transposed rotations, inverted poses: warnings, the rows stay as written
            problems += pose_convention_problems(report.table, bundle)
    report.fatal = fatal
    problems.sort(key=lambda q: q.line)
    report.errors = [q for q in problems if q.severity == ERROR]
    report.warnings = [q for q in problems if q.severity == WARNING]
    if max_problems is not None:  # each kind kept its first ones: these are the first
        # a stop at the deadline is always said, wherever in the file it came
        stop = [q for q in report.errors if q.kind == "deadline"]
        first = [q for q in report.errors if q.kind != "deadline"]
        keep = max(0, max_problems - len(stop))
        for q in first[keep:] + report.warnings[max_problems:]:
            omitted[(q.severity, q.kind)] += 1
        report.errors = sorted(first[:keep] + stop, key=lambda q: q.line)
        report.warnings = report.warnings[:max_problems]
    for (severity, kind), k in sorted(omitted.items()):
        report.omitted.setdefault(severity, {})[kind] = k
    return report


__all__ = ["HEADER", "ROTATION_TOL", "validate_file", "check_rows", "table_of"]
