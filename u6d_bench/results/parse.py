"""Bytes of a result file -> numeric columns with line numbers, and what stopped a line.

The BOP19 result format: ``scene_id,im_id,obj_id,score,R,t,time``, one estimate per line,
``R`` 9 space-separated numbers (row-major), ``t`` 3 numbers in millimetres, ``time`` in
seconds (-1 if unknown). Plain text or gzip (detected from the bytes, not the name).

Parsing is vectorised: every line whose shape is right (7 fields, 9 numbers in R, 3 in
t, one in each other field) and whose characters can only form numbers is parsed in one
call of pandas' C reader; only the other lines go through a slow per-line path, which
names the exact field and value that is wrong. That keeps 10^6 rows to a few seconds.
"""

from __future__ import annotations

import csv
import difflib
import io
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.results.problems import ERROR, WARNING, Problem, shorten

#: The BOP19 column order.
COLUMNS = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")
HEADER = ",".join(COLUMNS)
#: Numbers per field.
WIDTHS = {"R": 9, "t": 3}
_NUMBER = re.compile(
    r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf|infinity)\Z", re.IGNORECASE
)
_FIELD_HELP = {
    "R": "R must be 9 space-separated numbers: the rotation, row-major",
    "t": "t must be 3 space-separated numbers: the translation in millimetres",
}


@dataclass
class Parsed:
    """Rows of a result file that have the right shape and only numbers in them.

    Values may still be NaN, inf, non-integral ids or non-rotations: the checks in
    :mod:`u6d_bench.results.validate` judge those.
    """

    columns: tuple[str, ...] = COLUMNS
    line: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    values: dict[str, np.ndarray] = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)
    n_rows: int = 0
    fatal: bool = False
    #: ``max |R^T R - I|`` per row, filled by the checks (reused when building the table).
    rotation_error: np.ndarray | None = None
    #: The rows the BOP modes score (what the toolkit reads), filled by the checks in
    #: the BOP modes (None otherwise).
    toolkit_rows: np.ndarray | None = None

    def __post_init__(self):
        if not self.values:
            self.values = _empty_values()


def _empty_values() -> dict[str, np.ndarray]:
    return {c: np.zeros((0, WIDTHS[c]) if c in WIDTHS else 0) for c in COLUMNS}


def _line_of(raw: bytes, offset: int) -> int:
    return raw.count(b"\n", 0, max(offset, 0)) + 1


def _fatal(problems: list[Problem], line: int, kind: str, message: str, fix: str, value=""):
    problems.append(Problem(line, "", shorten(value), message, fix, ERROR, kind))
    return None


def decode(path: Path, raw: bytes, problems: list[Problem]) -> str | None:
    """The file's text (gzip undone, BOM dropped), or None with a fatal problem added."""
    if raw[:2] == b"\x1f\x8b":
        d = zlib.decompressobj(wbits=47)
        out = []
        try:
            data = raw
            while data:
                out.append(d.decompress(data))
                if not d.eof:
                    break
                data = d.unused_data.lstrip(b"\x00")  # zero padding is allowed (gzip)
                if data and data[:2] != b"\x1f\x8b":
                    got = b"".join(out)
                    return _fatal(
                        problems, got.count(b"\n") + 1, "gzip_trailing",
                        f"trailing garbage after gzip member {len(out)}: {len(data)} bytes "
                        "that are not another gzip member",
                        "re-create the .csv.gz (gzip results.csv) or submit the plain .csv.",
                    )
                if data:  # another gzip member follows (cat a.gz b.gz, pigz -i, bgzip)
                    d = zlib.decompressobj(wbits=47)
        except zlib.error as e:
            got = b"".join(out)
            return _fatal(
                problems, got.count(b"\n") + 1, "gzip_corrupt",
                f"gzip data is corrupt ({e}) after {len(got)} bytes of text",
                "re-create the .csv.gz (gzip results.csv) or submit the plain .csv.",
            )
        raw = b"".join(out)
        if not d.eof:
            last = raw.count(b"\n") + 1
            return _fatal(
                problems, last, "gzip_truncated",
                f"gzip file is truncated: it ends after {len(raw)} bytes of text, inside "
                f"line {last}",
                "the upload or compression was cut short: re-create the .csv.gz or submit "
                "the plain .csv.",
            )
    elif path.name.endswith(".gz"):
        problems.append(
            Problem(1, "", "", "file is named .gz but is not gzip-compressed; read as text",
                    "rename it to .csv, or compress it with gzip.", WARNING, "gz_name")
        )
    if raw[:2] in (b"PK", b"BZ") or raw[:6] == b"\xfd7zXZ\x00":
        kind = {b"PK": "zip", b"BZ": "bzip2"}.get(raw[:2], "xz")
        return _fatal(
            problems, 1, "archive", f"file is a {kind} archive, not a CSV",
            "unpack it and give the .csv (or compress with gzip: .csv.gz).",
        )
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return _fatal(
            problems, 1, "encoding", "file is UTF-16 text", "save it as UTF-8 (or ASCII) text."
        )
    nul = raw.find(b"\x00")
    if nul >= 0:
        return _fatal(
            problems, _line_of(raw, nul), "binary",
            f"file is not text: binary data (a NUL byte at byte {nul})",
            "give the CSV text file itself (scene_id,im_id,obj_id,score,R,t,time).",
        )
    if raw[:3] == b"\xef\xbb\xbf":  # UTF-8 BOM (Excel): accepted
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        return _fatal(
            problems, _line_of(raw, e.start), "encoding",
            f"file is not UTF-8 text (byte 0x{raw[e.start]:02x} at byte {e.start})",
            "save it as UTF-8 (or ASCII) text; the file should hold only numbers and commas.",
            value=raw[max(e.start - 20, 0) : e.start + 20].decode("utf-8", "replace"),
        )


def _header(fields: list[str], line: int, problems: list[Problem]) -> tuple[str, ...] | None:
    names = [f.strip() for f in fields]
    bad = []
    seen = set()
    for n in names:
        if n in seen:
            bad.append(Problem(line, n, n, f"column {n!r} appears twice in the header",
                               f"the header must be exactly {HEADER}.", ERROR, "header"))
        seen.add(n)
    missing = [c for c in COLUMNS if c not in names]
    for n in names:
        if n in COLUMNS:
            continue
        if n == "":
            bad.append(Problem(line, "", "", "empty column name in the header (a stray comma?)",
                               f"the header must be exactly {HEADER}.", ERROR, "header"))
            continue
        guess = [c for c in missing if c.lower() == n.lower().replace(" ", "_")]
        guess = guess or difflib.get_close_matches(n, missing, n=1, cutoff=0.5)
        if guess:
            missing.remove(guess[0])
            bad.append(Problem(line, n, n, f"misspelled column {n!r}: did you mean {guess[0]!r}?",
                               f"rename it to {guess[0]!r}; the header is {HEADER}.", ERROR,
                               "header"))
        else:
            bad.append(Problem(line, n, n, f"unexpected column {n!r}",
                               f"remove it; the header must be exactly {HEADER}.", ERROR,
                               "header"))
    for c in missing:
        fix = "add it (-1 where the time is unknown)" if c == "time" else "add it"
        bad.append(Problem(line, c, "", f"missing column {c!r}",
                           f"{fix}; the header must be exactly {HEADER}.", ERROR, "header"))
    if bad:
        problems.extend(bad)
        return None
    if tuple(names) != COLUMNS:
        problems.append(Problem(
            line, "", ",".join(names), "columns are not in BOP's order (read by name here, "
            "but BOP's own tools read them by position)", f"write the header as {HEADER}.",
            WARNING, "column_order"))
    return tuple(names)


def _unquote(text: str, problems: list[Problem]) -> str:
    """The text with standard CSV quoting (``"..."`` around whole fields) removed, and one
    warning counting the lines it was removed from: BOP's toolkit splits lines on commas
    and would not read them. A line whose quoted field holds a comma is left as it is
    (the slow path then names the field)."""
    lines = text.split("\n")
    first, n = 0, 0
    for i, line in enumerate(lines):
        if '"' not in line:
            continue
        try:
            fields = next(csv.reader([line], strict=True))
        except (csv.Error, StopIteration):
            continue
        if any("," in f or '"' in f for f in fields):
            continue
        lines[i] = ",".join(fields)
        n += 1
        first = first or i + 1
    if not n:
        return text
    problems.append(Problem(
        first, "", "", f"{n} line(s) have quoted fields (\"...\"): read with standard CSV "
        "quoting", "write the fields without quotes: BOP's toolkit (load_bop_results) "
        "splits lines on commas and does not remove them", WARNING, "quoted_fields"))
    return "\n".join(lines)


def _line_problems(
    lineno: int, s: str, cols: tuple[str, ...], widths: list[int]
) -> tuple[list[Problem], list[float] | None]:
    """The slow path: why one line is not a row, or its numbers if it is one."""
    fields = s.split(",")
    if len(fields) != len(cols):
        return [Problem(
            lineno, "", shorten(s),
            f"expected {len(cols)} comma-separated fields, found {len(fields)}",
            f"write one estimate per line as {','.join(cols)} (R and t space-separated).",
            ERROR, "field_count")], None
    out, nums = [], []
    for c, w, f in zip(cols, widths, fields):
        toks = f.split()
        if not toks:
            out.append(Problem(lineno, c, "", f"empty {c} field",
                               f"write {w} number{'s' if w > 1 else ''} in {c}.", ERROR,
                               "empty_field"))
            continue
        if len(toks) != w:
            what = _FIELD_HELP.get(c, f"{c} must be one number")
            out.append(Problem(lineno, c, shorten(f.strip()), f"{what}, found {len(toks)}",
                               f"write exactly {w} number{'s' if w > 1 else ''} in {c}.",
                               ERROR, f"{c}_count" if c in WIDTHS else "field_count"))
            continue
        for tok in toks:
            if _NUMBER.match(tok) is None:
                quoted = '"' in tok or "'" in tok
                out.append(Problem(
                    lineno, c, shorten(tok),
                    f"{c} is not a number" + (" (it has a quote character)" if quoted
                                              else ""),
                    "write plain decimal numbers (e.g. 0.5, -12.25, 1e-3)" + (
                        "; quotes: standard CSV quoting (\"...\" around a whole field) is "
                        "read, other quotes are not" if quoted else "") + ".",
                    ERROR, "not_a_number"))
                break
            nums.append(float(tok))
    return out, (None if out else nums)


#: Commas become this number for the bulk read, so field boundaries survive it (short:
#: it is parsed 6 times per row). A genuine 9e9 in a file only sends its line down the
#: slow path, which reads it correctly.
_COMMA = "9e9"


def _bulk(body: str, widths: list[int]) -> np.ndarray | None:
    """Read the data lines in one call of pandas' C reader.

    Commas are replaced by a sentinel number and each line read as whitespace-separated
    numbers; a line is well-formed iff the sentinel sits exactly at the comma positions
    (and nowhere else) and every other token is a number.

    Returns
    -------
    (n, k) float or None
        The field numbers of each line (k = sum(widths)); all-NaN rows where a line is
        not well-formed (the slow path then says why). None if the reader failed.
    """
    import pandas as pd

    n_tok = sum(widths)
    n_all = n_tok + len(widths) - 1
    # A first line of exactly ``n_all`` tokens: pandas infers an implicit (Multi)Index
    # from a first line with more fields than names, which on a row of 10^6 tokens costs
    # minutes and gigabytes; after a well-shaped first line, any longer line makes the C
    # reader stop at once ("Expected n fields in line k"), and the slow path says why.
    guard = " ".join(["0"] * n_all) + "\n"
    try:
        df = pd.read_csv(
            io.StringIO(guard + body.replace(",", f" {_COMMA} ")), sep=r"\s+", header=None,
            engine="c", quoting=csv.QUOTE_NONE, names=range(n_all), skip_blank_lines=False,
            index_col=None,
        )
    except Exception:  # too many tokens on a line, or any other surprise: slow path
        return None
    if df.index.nlevels != 1 or len(df.columns) != n_all:  # never expected; be safe
        return None
    df = df.iloc[1:]
    if all(dt.kind in "iuf" for dt in df.dtypes):
        a = df.to_numpy(dtype=np.float64)
    else:  # a non-number somewhere: coerce column by column (NaN marks the bad lines)
        a = np.stack([np.asarray(pd.to_numeric(df[c], errors="coerce"), dtype=np.float64)
                      for c in df.columns], axis=1)
    sentinel = float(_COMMA)
    comma_pos = np.cumsum(widths[:-1]) + np.arange(len(widths) - 1)
    value_pos = np.setdiff1d(np.arange(n_all), comma_pos)
    vals = a[:, value_pos]
    ok = (a[:, comma_pos] == sentinel).all(1)
    ok &= ~(np.isnan(vals) | (vals == sentinel)).any(1)
    vals[~ok] = np.nan
    return vals


#: Characters Python's str.split/strip treat as whitespace but pandas does not (or
#: control characters): a body with any of them takes the general line-by-line path.
_ODD_SPACE = re.compile(
    "[\x00-\x08\x0b-\x1f\x7f\x85\xa0\u1680\u2000-\u200a\u2028\u2029\u202f"
    "\u205f\u3000]"
)
_BLANK_LINE = re.compile(r"(?:^|\n)[ \t]*(?:\n|$)")
#: Every ASCII byte that may appear in an ordinary body (tab, newline, printables).
_ORDINARY_ASCII = bytes([9, 10, *range(32, 127)])


def _has_odd_space(body: str) -> bool:
    """Whether ``body`` holds a character of ``_ODD_SPACE`` (fast for ASCII text)."""
    if body.isascii():
        # bytes.translate deletes in C at memory speed; a regex scan is ~10x slower.
        return bool(body.encode("ascii").translate(None, _ORDINARY_ASCII))
    return _ODD_SPACE.search(body) is not None


def _has_blank_line(body: str) -> bool:
    """Whether a line of ``body`` is empty or only spaces and tabs."""
    if not body or "\n\n" in body or body.startswith("\n") or body.endswith("\n"):
        return True
    # A whitespace-only line needs a newline followed by a space or tab, or such a start.
    if "\n " not in body and "\n\t" not in body and not body.startswith((" ", "\t")):
        return False
    return _BLANK_LINE.search(body) is not None


def _empty(out: Parsed, line: int, header: bool) -> Parsed:
    if header:
        msg = ("file has a header but no estimates; every GT instance will count as missing",
               "write one line per estimate.")
    else:
        msg = ("file is empty: no header and no estimates; every GT instance will count as "
               "missing", f"write the header {HEADER} and one line per estimate.")
    out.problems.append(Problem(line, "", "", msg[0], msg[1], WARNING, "empty_file"))
    return out


def parse_text(text: str, *, bop: bool = False) -> Parsed:
    """Parse the decoded text of a result file.

    Parameters
    ----------
    text : str
    bop : bool
        The BOP modes' reading: a header line that contains BOP's header among other
        names is skipped and the rows read by position, as the toolkit's
        ``inout.load_bop_results`` does (a warning), instead of a header error.

    Returns
    -------
    Parsed
        The numeric rows (file order) with their 1-based line numbers and every
        problem of shape, header or number found on the way.
    """
    out = Parsed()
    problems = out.problems
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    if '"' in text:
        text = _unquote(text, problems)
    # The first non-blank line (only the head of the file is scanned).
    pos, first = 0, 0
    while True:
        nl = text.find("\n", pos)
        end = len(text) if nl < 0 else nl
        if text[pos:end].strip():
            break
        if nl < 0:
            return _empty(out, 1, header=False)
        pos, first = nl + 1, first + 1
    fields = text[pos:end].strip().split(",")
    if bop and HEADER in text[pos:end] and [f.strip() for f in fields] != list(COLUMNS):
        # The toolkit skips a first line that contains its header and reads every row's
        # 7 fields by position: so do the BOP modes.
        problems.append(Problem(
            first + 1, "", shorten(text[pos:end].strip()), "the header has more than BOP's "
            "column names; read as BOP's 7 columns by position, as the toolkit does",
            f"write the header as {HEADER}.", WARNING, "header_extra"))
        fields = list(COLUMNS)
    if len(fields) == len(COLUMNS) and _NUMBER.match(fields[0].strip()):
        problems.append(Problem(
            first + 1, "", "", "no header line: columns assumed in BOP's order",
            f"add the header line {HEADER}.", WARNING, "no_header"))
        cols: tuple[str, ...] = COLUMNS
        body, start = text[pos:], first
    else:
        named = _header(fields, first + 1, problems)
        if named is None:
            out.fatal = True
            return out
        cols = named
        body, start = text[end + 1 :], first + 1
    out.columns = cols
    widths = [WIDTHS.get(c, 1) for c in cols]
    n_tok = sum(widths)
    body = body.rstrip()
    if not body:
        return _empty(out, first + 1, header=True)
    if not _has_odd_space(body) and not _has_blank_line(body):
        # Common case: one row per line, nothing odd; no per-line Python work at all.
        n = body.count("\n") + 1
        line_no = start + 1 + np.arange(n, dtype=np.int64)
        vals = _bulk(body, widths)
        split_rows = None

        def row(i: int) -> str:
            nonlocal split_rows
            if split_rows is None:
                split_rows = body.split("\n")
            return split_rows[i].strip()
    else:
        lines = body.split("\n")
        stripped = [x.strip() for x in lines]
        idx = [i for i, x in enumerate(stripped) if x]
        blank = [start + i + 1 for i in range(idx[-1] + 1) if not stripped[i]]
        if blank:
            problems.append(Problem(
                blank[0], "", "", f"{len(blank)} blank line(s) between rows, ignored", "",
                WARNING, "blank_lines"))
        rows = [stripped[i] for i in idx]
        n = len(rows)
        line_no = start + 1 + np.asarray(idx, dtype=np.int64)
        vals = _bulk("\n".join(rows), widths)

        def row(i: int) -> str:
            return rows[i]
    out.n_rows = n
    if vals is None or len(vals) != n:
        # The reader refused (a line with too many tokens): find the well-shaped lines
        # one by one, read those in bulk, send the rest down the slow path.
        shaped = [i for i in range(n) if [len(f.split()) for f in row(i).split(",")] == widths]
        vals = np.full((n, n_tok), np.nan)
        part = _bulk("\n".join(row(i) for i in shaped), widths) if shaped else None
        if part is not None and len(part) == len(shaped):
            vals[shaped] = part
    good = ~np.isnan(vals).any(axis=1)
    fast = np.flatnonzero(good)
    vals = vals[fast]
    slow_lines, slow_vals = [], []
    for i in np.flatnonzero(~good):
        probs, nums = _line_problems(int(line_no[i]), row(int(i)), cols, widths)
        problems.extend(probs)
        if nums is not None:
            slow_lines.append(int(line_no[i]))
            slow_vals.append(nums)
    all_lines = np.concatenate([line_no[fast], np.asarray(slow_lines, dtype=np.int64)])
    all_vals = np.concatenate([vals, np.asarray(slow_vals, dtype=np.float64).reshape(-1, n_tok)])
    order = np.argsort(all_lines, kind="stable")
    out.line = all_lines[order]
    all_vals = all_vals[order]
    offset = 0
    for c, w in zip(cols, widths):
        v = all_vals[:, offset : offset + w]
        out.values[c] = v if c in WIDTHS else v[:, 0].copy()
        offset += w
    return out


def read_bytes(path: str | Path) -> bytes:
    """The file's bytes (U6DError if it cannot be read)."""
    path = Path(path)
    if not path.exists():
        raise U6DError("result file not found", path=path, hint="check the path.")
    if path.is_dir():
        raise U6DError("is a folder, not a result file", path=path,
                       hint="give the .csv (or .csv.gz) file.")
    try:
        return path.read_bytes()
    except OSError as e:
        raise U6DError(f"cannot read the result file ({e.strerror})", path=path) from None


def parse_file(path: str | Path, *, bop: bool = False) -> Parsed:
    """:func:`decode` + :func:`parse_text` for a file on disk.

    ``bop``: the BOP modes' reading (:func:`parse_text`), and a warning for every reason
    the toolkit's own scripts would reject the file
    (:func:`u6d_bench.results.toolkit_rules.toolkit_rejections`).
    """
    path = Path(path)
    problems: list[Problem] = []
    raw = read_bytes(path)
    text = decode(path, raw, problems)
    if text is None:
        return Parsed(problems=problems, fatal=True)
    parsed = parse_text(text, bop=bop)
    parsed.problems[:0] = problems
    if bop:
        from u6d_bench.results.toolkit_rules import toolkit_rejections

        parsed.problems += toolkit_rejections(raw, text, parsed)
    return parsed
