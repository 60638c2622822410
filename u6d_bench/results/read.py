"""Read a result file into a :class:`~u6d_bench.records.ResultTable`, validating first."""

from __future__ import annotations

import warnings
from pathlib import Path

from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.records import ResultTable
from u6d_bench.results.problems import ValidationReport
from u6d_bench.results.validate import validate_file


class InvalidResultFile(U6DError):
    """A result file refused: its problems are in the validation report it carries.

    The message names the file and the line of the first problem (as every
    :class:`~u6d_bench.errors.U6DError`); callers that list every problem, as
    ``u6d-eval`` does, read them from ``report``.

    Attributes
    ----------
    report : ValidationReport
        What :func:`~u6d_bench.results.validate_file` found (``.errors``, ``.warnings``,
        ``.table`` with the valid rows, or None for a whole-file error).
    reason : str
        "invalid" (errors in the file) or "units" (t looks like another unit than mm:
        a warning that the caller chose to refuse).
    """

    def __init__(self, message: str, *, report: ValidationReport | None = None,
                 reason: str = "invalid", **where) -> None:
        # report has a default so that the exception survives pickling (multiprocessing)
        self.report = report
        self.reason = reason
        super().__init__(message, **where)


def read_results(
    path: str | Path, *, bundle=None, skip_invalid_rows: bool = False
) -> ResultTable:
    """Parse and validate a BOP19 result CSV (``.csv`` or ``.csv.gz``).

    Parameters
    ----------
    path : str or Path
        ``scene_id,im_id,obj_id,score,R,t,time``; R row-major, t in mm, time in s.
    bundle : Bundle, optional
        Check ids against this split (see :func:`~u6d_bench.results.validate_file`).
    skip_invalid_rows : bool
        Drop rows with errors (with a :class:`~u6d_bench.errors.U6DWarning` saying how
        many) instead of refusing the file. Whole-file errors still raise.

    Returns
    -------
    ResultTable
        Metres; ``line`` holds each row's 1-based line in the file.

    Raises
    ------
    InvalidResultFile
        The file is invalid (first problem named, with its line; ``.report`` has all).
    """
    report = validate_file(path, bundle=bundle)
    return checked_table(report, skip_invalid_rows=skip_invalid_rows, path=path)


def checked_table(
    report: ValidationReport, *, skip_invalid_rows: bool = False, warn: bool = True,
    path: str | Path | None = None,
) -> ResultTable:
    """The rows a validation report accepts, or :class:`InvalidResultFile`.

    What :func:`read_results` does after parsing, for callers that hold the report (the
    file is parsed once).

    Parameters
    ----------
    report : ValidationReport
        From :func:`~u6d_bench.results.validate_file`.
    skip_invalid_rows : bool
        Accept the valid rows of a file with row errors.
    warn : bool
        Say with a :class:`~u6d_bench.errors.U6DWarning` how many rows were dropped and
        which rotations were projected.
    path : str or Path, optional
        The file as the user named it, for the messages (default ``report.path``).

    Raises
    ------
    InvalidResultFile
        With errors, unless they are row errors and ``skip_invalid_rows``.
    """
    path = report.path if path is None else path
    if warn:
        _say_projected_rotations(path, report)
    if report.ok:
        assert report.table is not None  # no error, so nothing fatal: the table was made
        return report.table
    first = report.errors[0]
    n_lines = len(report.invalid_lines)
    if report.fatal or report.table is None or not skip_invalid_rows:
        more = f" (and {len(report.errors) - 1} more errors)" if len(report.errors) > 1 else ""
        hint = f"{first.fix} " if first.fix else ""
        if report.fatal or report.table is None:
            hint += f"Run `u6d-validate {path}` for the full list."
        else:
            hint += (f"Run `u6d-validate {path}` for every problem, or pass "
                     f"--skip-invalid-rows to drop the {n_lines} invalid rows.")
        raise InvalidResultFile(f"invalid result file: {first.message}{more}", report=report,
                                path=path, line=first.line, hint=hint)
    if warn:
        warnings.warn(
            f"{path}: dropped {report.n_rows - len(report.table)} invalid rows of "
            f"{report.n_rows} (first: line {first.line}: {first.message})",
            U6DWarning,
            stacklevel=3,
        )
    return report.table


def _say_projected_rotations(path, report) -> None:
    """A repaired rotation is never silent: one warning with the count and the first line."""
    hits = [w for w in report.warnings if w.kind == "rotation_projected"]
    if hits:
        warnings.warn(
            f"{path}: {len(hits)} rotation(s) off orthonormal by more than rounding; "
            f"first: line {hits[0].line}: {hits[0].message}",
            U6DWarning,
            stacklevel=4,
        )
