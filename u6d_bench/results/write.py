"""Write result files in the BOP19 format: all at once, or one image at a time.

Numbers are written with Python's shortest round-trip representation, so a table
written and read back is bit-identical (t is converted m -> mm on the way out).
"""

from __future__ import annotations

import gzip
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.files import atomic_write, require_dir
from u6d_bench.records import Estimate, ResultTable
from u6d_bench.results.parse import HEADER


def _as_table(rows: ResultTable | Sequence[Estimate] | Iterable[Estimate]) -> ResultTable:
    if isinstance(rows, ResultTable):
        return rows
    rows = list(rows)
    for r in rows:
        if not isinstance(r, Estimate):
            raise U6DError(
                f"cannot write a {type(r).__name__} as a result row",
                hint="give a ResultTable or a list of u6d_bench.records.Estimate.",
            )
    return ResultTable.from_estimates(rows)


def format_rows(table: ResultTable) -> str:
    """The CSV lines (no header) of ``table``, each ending in a newline.

    Raises
    ------
    U6DError
        A non-finite value (the validator would refuse the file).
    """
    n = len(table)
    if n == 0:
        return ""
    R = np.asarray(table.R, dtype=np.float64).reshape(n, 9)
    t = np.asarray(table.t_m, dtype=np.float64).reshape(n, 3) * 1000.0
    score = np.asarray(table.score, dtype=np.float64).reshape(n)
    time = np.asarray(table.time_s, dtype=np.float64).reshape(n)
    fin = np.isfinite(R).all(1) & np.isfinite(t).all(1) & np.isfinite(score) & np.isfinite(time)
    if not fin.all():
        i = int(np.flatnonzero(~fin)[0])
        raise U6DError(
            f"estimate {i} (scene {table.scene_id[i]}, image {table.im_id[i]}, object "
            f"{table.obj_id[i]}) has a NaN or inf value",
            hint="drop estimates that failed instead of writing NaN.",
        )
    ids = np.stack([table.scene_id, table.im_id, table.obj_id], 1).astype(np.int64).tolist()
    parts = [
        f"{a},{b},{c},{s!r},{' '.join(map(repr, r))},{' '.join(map(repr, tt))},{tm!r}\n"
        for (a, b, c), s, r, tt, tm in zip(
            ids, score.tolist(), R.tolist(), t.tolist(), time.tolist()
        )
    ]
    return "".join(parts)


def write_results(
    path: str | Path, table_or_estimates: ResultTable | Iterable[Estimate]
) -> Path:
    """Write a whole result file atomically (``.gz`` in the name: gzip-compressed).

    Parameters
    ----------
    path : str or Path
        Output file; replaced only when the new one is complete.
    table_or_estimates : ResultTable or iterable of Estimate
        Metres inside; written in mm.

    Returns
    -------
    Path
    """
    path = Path(path)
    table = _as_table(table_or_estimates)
    data = (HEADER + "\n" + format_rows(table)).encode("ascii")
    if path.name.endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    require_dir(path.parent, hint="create it first.")
    atomic_write(path, data)
    return path


class ResultWriter:
    """Append one image's estimates at a time, flushed, so a crashed run can resume.

    Parameters
    ----------
    path : str or Path
        The result file (``.csv``, or ``.csv.gz``: one gzip member per image, which
        readers see as one stream).
    resume : bool
        If the file exists, keep its rows and remember which images are done
        (:meth:`done`); a half-written last line (a crash mid-write) is cut off.
        ``False`` starts the file afresh.

    Examples
    --------
    >>> with ResultWriter("results.csv") as w:           # doctest: +SKIP
    ...     for frame in frames:
    ...         if not w.done(frame.scene_id, frame.im_id):
    ...             w.write_image(estimator.estimate(frame, ...))

    Images with no estimates write nothing, so a resumed run estimates them again.
    """

    def __init__(self, path: str | Path, *, resume: bool = True) -> None:
        self.path = Path(path)
        self._gz = self.path.name.endswith(".gz")
        self.images: set[tuple[int, int]] = set()
        self.rows_written = 0
        if resume and self.path.exists() and self.path.stat().st_size > 0:
            self._resume()
        else:
            self._write(HEADER + "\n")

    def _resume(self) -> None:
        from u6d_bench.results.validate import validate_file

        if not self._gz:
            data = self.path.read_bytes()
            cut = data.rfind(b"\n") + 1
            if cut < len(data):  # a crash mid-line: drop the partial row
                with open(self.path, "r+b") as f:
                    f.truncate(cut)
        report = validate_file(self.path)
        if not report.ok:
            first = report.errors[0]
            raise U6DError(
                f"cannot resume: the existing file is invalid ({first.message})",
                path=self.path, line=first.line,
                hint="delete it (or pass resume=False) to start again.",
            )
        t = report.table
        assert t is not None  # a valid report always carries its table
        self.images = set(zip(t.scene_id.tolist(), t.im_id.tolist()))
        self.rows_written = len(t)

    def _write(self, text: str) -> None:
        data = text.encode("ascii")
        if self._gz:
            with open(self.path, "ab") as f:
                f.write(gzip.compress(data, mtime=0))
                f.flush()
        else:
            with open(self.path, "ab") as f:
                f.write(data)
                f.flush()

    def done(self, scene_id: int, im_id: int) -> bool:
        """Whether this image's rows are already in the file."""
        return (int(scene_id), int(im_id)) in self.images

    def __contains__(self, key: tuple[int, int]) -> bool:
        return self.done(*key)

    def write_image(self, rows: ResultTable | Iterable[Estimate]) -> int:
        """Append all estimates of one image (whole, in one write) and flush.

        Parameters
        ----------
        rows : ResultTable or iterable of Estimate
            Every row must have the same (scene_id, im_id); their ``time_s`` must agree.

        Returns
        -------
        int
            Rows written.
        """
        table = _as_table(rows)
        if len(table) == 0:
            return 0
        keys = set(zip(table.scene_id.tolist(), table.im_id.tolist()))
        if len(keys) != 1:
            raise U6DError(
                f"write_image got rows of {len(keys)} images {sorted(keys)[:3]}",
                path=self.path, hint="call write_image once per image.",
            )
        key = keys.pop()
        if len(set(np.asarray(table.time_s).tolist())) != 1:
            raise U6DError(
                f"rows of image {key} have different times",
                path=self.path, hint="give every row of an image the image's total time.",
            )
        if key in self.images:
            raise U6DError(
                f"image (scene {key[0]}, image {key[1]}) is already in the file",
                path=self.path, hint="check done() before estimating an image.",
            )
        self._write(format_rows(table))
        self.images.add(key)
        self.rows_written += len(table)
        return len(table)

    def close(self) -> None:
        """Nothing stays open between writes; kept for symmetry with files."""

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
