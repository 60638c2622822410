"""Why the BOP toolkit's own scripts would reject a result file that u6d-bench reads.

The toolkit's reader (``bop_toolkit_lib.inout.load_bop_results``, used by
``scripts/check_results_bop19.py``, the evaluation scripts and the BOP server's checker)
opens the file as text and, line by line, skips line 1 if it contains
``scene_id,im_id,obj_id,score,R,t,time``, splits every other line at commas (7 fields)
and reads the ids with ``int()``, the rest with ``float()``. ``check_bop_results`` then
fails an empty file ("Empty results") and times that differ within an image.

u6d-bench reads more than that (gzip, a BOM, blank lines, columns by name, ids written
``4.0``), so a file that it scores can still be refused there. In the BOP modes
(``u6d-validate --bop``, ``u6d-eval --bop19/--bop24``) each such reason is one warning
of kind :data:`KIND`, with the count and the first line, so that users validate here
before they submit there.
"""

from __future__ import annotations

import re

import numpy as np

from u6d_bench.results.parse import HEADER, Parsed
from u6d_bench.results.problems import WARNING, Problem

#: Problem kind of every finding of this module.
KIND = "toolkit_rejects"
_WHO = "the BOP toolkit (check_results_bop19.py, eval_bop*_pose.py, the BOP server) "
#: A data line whose three ids are what Python's int() reads (sign, digits, spaces).
_INT_IDS = re.compile(r"[ \t]*[+-]?\d+[ \t]*,[ \t]*[+-]?\d+[ \t]*,[ \t]*[+-]?\d+[ \t]*,")
#: The start of every line that does not begin so (one scan of the text, in C).
_NOT_INT_IDS = re.compile(r"^(?!" + _INT_IDS.pattern + ")", re.M)


def _problem(line: int, message: str, fix: str, value: str = "") -> Problem:
    return Problem(line, "", value, _WHO + message, fix, WARNING, KIND)


def _lines_of(text: str) -> list[str]:
    """The lines as Python's text-mode iteration gives them (universal newlines)."""
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def _non_integer_id_lines(lines: list[str], parsed: Parsed, skip_first: bool) -> np.ndarray:
    """Lines (1-based) of the rows read whose ids Python's int() would refuse."""
    if not len(parsed.line):
        return np.zeros(0, np.int64)
    body = "\n".join(lines)
    starts = np.array([m.start() for m in _NOT_INT_IDS.finditer(body)], dtype=np.int64)
    if not len(starts):
        return starts
    nl = np.array([m.start() for m in re.finditer("\n", body)], dtype=np.int64)
    at = np.searchsorted(nl, starts, side="left") + 1
    if skip_first:
        at = at[at != 1]
    return at[np.isin(at, parsed.line)]


def toolkit_rejections(raw: bytes, text: str, parsed: Parsed) -> list[Problem]:
    """One warning per reason ``load_bop_results`` / ``check_bop_results`` would fail.

    Parameters
    ----------
    raw : bytes
        The file as stored (gzip detection, BOM).
    text : str
        Its decoded text (:func:`u6d_bench.results.parse.decode`).
    parsed : Parsed
        What u6d-bench read from it (rows and their lines).

    Returns
    -------
    list[Problem]
        Warnings of kind :data:`KIND`, each naming the line where it shows.
    """
    out: list[Problem] = []
    if raw[:2] == b"\x1f\x8b":
        out.append(_problem(1, "opens the file as text and fails on gzip data",
                            "submit the uncompressed .csv (gunzip it)."))
    lines = _lines_of(text)
    if lines and lines[-1] == "":
        lines = lines[:-1]  # the newline that ends the last line is no extra line
    first = lines[0] if lines else ""
    header_skipped = HEADER in first
    if raw.lstrip(b"\x1f\x8b")[:3] == b"\xef\xbb\xbf" and not header_skipped:
        out.append(_problem(1, "reads a byte-order mark (BOM) before the first id with "
                            "int() and fails", "save the file as UTF-8 without a BOM."))
    if first.strip() and not header_skipped and not _INT_IDS.match(first) \
            and "," in first and not first.strip()[:1].isdigit():
        out.append(_problem(1, f"reads line 1 as data unless it contains {HEADER} "
                            "exactly (in that order, without spaces), and fails on it",
                            f"write the header as {HEADER}.", first.strip()[:60]))
    blank = [i + 1 for i, s in enumerate(lines) if not s.strip()]
    if blank:
        out.append(_problem(blank[0], f"fails on blank lines ({len(blank)} here, first: line "
                            f"{blank[0]}): every line must hold 7 comma-separated fields",
                            "remove the blank lines (also at the end of the file)."))
    bad_ids = _non_integer_id_lines(lines, parsed, skip_first=header_skipped)
    if len(bad_ids):
        at = int(bad_ids[0])
        out.append(_problem(at, f"reads the ids with int(), which fails on ids written as "
                            f"decimals or exponents such as 4.0 or 4e0 ({len(bad_ids)} rows, "
                            f"first: line {at})",
                            "write scene_id, im_id and obj_id as plain integers.",
                            lines[at - 1].split(",")[0].strip()[:60]))
    if parsed.n_rows == 0 and not parsed.fatal:
        out.append(_problem(1, "reports 'Empty results' for a file without estimates "
                            "(check_results_bop19.py fails it)", "write one line per estimate."))
    return out


__all__ = ["KIND", "toolkit_rejections"]
