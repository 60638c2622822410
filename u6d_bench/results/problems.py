"""What validation finds: one :class:`Problem` per finding, gathered in a report."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self

from u6d_bench.records import ResultTable

ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Problem:
    """One finding about a result file.

    Parameters
    ----------
    line : int
        1-based line of the file (file-level findings name the line where they show).
    column : str
        The column concerned ("" for a whole line or the file).
    value : str
        The offending text, shortened to 60 characters.
    message : str
        What is wrong.
    fix : str
        How to fix it.
    severity : str
        "error" (the file is refused) or "warning" (accepted, but look).
    kind : str
        A short stable identifier of the check (used to group and count findings).
    """

    line: int
    column: str
    value: str
    message: str
    fix: str = ""
    severity: str = ERROR
    kind: str = ""

    def format(self, path: str | Path | None = None, where: str | None = None) -> str:
        """``WHERE: severity [column]: message (value: ...). Fix: ...``; ``where``
        defaults to ``PATH:LINE`` (or ``line N``)."""
        if where is None:
            where = f"{path}:{self.line}" if path is not None else f"line {self.line}"
        col = f" [{self.column}]" if self.column else ""
        val = f" (value: {self.value!r})" if self.value != "" else ""
        fix = f" Fix: {self.fix}" if self.fix else ""
        return f"{where}: {self.severity}{col}: {self.message}{val}.{fix}"

    def to_dict(self) -> dict:
        return {
            "line": self.line,
            "column": self.column,
            "value": self.value,
            "message": self.message,
            "fix": self.fix,
            "severity": self.severity,
            "kind": self.kind,
        }


def format_findings(problems: Iterable[Problem], render, max_per_kind: int | None = 20,
                    more: str = "") -> list[str]:
    """Findings in line order (errors before warnings on a line), each as ``render(p)``,
    at most ``max_per_kind`` of one kind (None: all); then one line per kind cut short,
    with its count and ``more`` (how to see them)."""
    out: list[str] = []
    shown: Counter[str] = Counter()
    hidden: Counter[str] = Counter()
    for p in sorted(problems, key=lambda p: (p.line, p.severity)):
        if max_per_kind is not None and shown[p.kind] >= max_per_kind:
            hidden[p.kind] += 1
            continue
        shown[p.kind] += 1
        out.append(render(p))
    for kind, n in sorted(hidden.items()):
        out.append(f"... and {n} more '{kind}' findings{more}")
    return out


class ProblemList(list["Problem"]):
    """A list of :class:`Problem` that keeps the first ``per_kind`` of each (severity,
    kind), in the order they are added, and only counts the others (``omitted``).

    The checks add each kind's findings in line order, so the first N findings of the
    whole file by line are always among the kept ones: a file with a bad value on every
    one of its 10^7 lines costs ``per_kind`` Problems per kind, not 10^7.
    ``per_kind`` None keeps everything (a plain list).
    """

    def __init__(self, per_kind: int | None = None) -> None:
        super().__init__()
        self.per_kind = per_kind
        self.omitted: Counter[tuple[str, str]] = Counter()  # (severity, kind) -> count
        self._kept: Counter[tuple[str, str]] = Counter()

    def room(self, severity: str, kind: str) -> int | None:
        """How many more findings of this severity and kind are kept (None: all)."""
        if self.per_kind is None:
            return None
        return max(0, self.per_kind - self._kept[(severity, kind)])

    def omit(self, severity: str, kind: str, n: int) -> None:
        """Count ``n`` findings that are not kept."""
        if n > 0:
            self.omitted[(severity, kind)] += n

    def append(self, p: Problem) -> None:
        key = (p.severity, p.kind)
        if self.per_kind is not None and self._kept[key] >= self.per_kind:
            self.omitted[key] += 1
            return
        self._kept[key] += 1
        super().append(p)

    def extend(self, problems: Iterable[Problem]) -> None:
        for p in problems:
            self.append(p)

    def __iadd__(self, problems: Iterable[Problem]) -> Self:  # type: ignore[override, misc]
        # (list's own __add__ returns a plain list: mypy asks both to agree)
        self.extend(problems)
        return self


def shorten(text: str, n: int = 60) -> str:
    """``text`` cut to ``n`` characters (with an ellipsis) for messages."""
    text = str(text)
    return text if len(text) <= n else text[: n - 3] + "..."


@dataclass(eq=False)
class ValidationReport:
    """Everything :func:`~u6d_bench.results.validate_file` found.

    Attributes
    ----------
    path : Path
        The file checked.
    errors, warnings : list[Problem]
        Sorted by line.
    table : ResultTable or None
        The rows without errors (metres), or None where the file could not be read at all
        (not text, truncated gzip, bad header, t in metres, ...).
    n_rows : int
        Data rows in the file (non-blank lines after the header).
    fatal : bool
        True when an error concerns the whole file, so that dropping rows cannot help.
    omitted : dict[str, dict[str, int]]
        Findings found but not listed, ``{"error": {kind: n}, "warning": {kind: n}}``
        (``validate_file(..., max_problems=N)`` lists the first N of each severity by
        line); empty when every finding is listed.
    """

    path: Path
    errors: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)
    table: ResultTable | None = None
    n_rows: int = 0
    fatal: bool = False
    #: The BOP modes' rows (``validate_file(..., bop=True)``): every row the toolkit's
    #: scripts read, scored by the BOP protocols (None outside the BOP modes).
    bop_table: ResultTable | None = None
    omitted: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def n_errors(self) -> int:
        """Errors found, listed or not."""
        return len(self.errors) + sum(self.omitted.get(ERROR, {}).values())

    @property
    def n_warnings(self) -> int:
        """Warnings found, listed or not."""
        return len(self.warnings) + sum(self.omitted.get(WARNING, {}).values())

    @property
    def ok(self) -> bool:
        """No errors (warnings allowed)."""
        return not self.errors

    @property
    def invalid_lines(self) -> list[int]:
        """Distinct lines that have at least one error."""
        return sorted({p.line for p in self.errors})

    def counts(self) -> dict[str, int]:
        """Number of findings per check kind (the ones not listed included)."""
        c = Counter(p.kind for p in self.errors + self.warnings)
        for per_kind in self.omitted.values():
            c.update(per_kind)
        return dict(c)

    def format(self, max_per_kind: int | None = 20) -> str:
        """Every problem with its line, value and fix, then a summary.

        Parameters
        ----------
        max_per_kind : int or None
            Show at most this many findings of one kind (the summary still counts all);
            None shows everything.
        """
        out = format_findings(self.errors + self.warnings, lambda p: p.format(self.path),
                              max_per_kind, more=" (use --all to list them)")
        n_omitted = self.n_errors + self.n_warnings - len(self.errors) - len(self.warnings)
        if n_omitted:
            out.append(f"... and {n_omitted} more findings not kept (only the first "
                       "ones of each severity are listed; the counts are of all)")
        out.append(self.summary())
        return "\n".join(out)

    def summary(self) -> str:
        n_bad = len(self.invalid_lines)
        lines = f"{n_bad} lines"
        if self.omitted.get(ERROR):  # the lines of the errors not kept are not known
            lines = f"at least {n_bad} lines"
        state = "OK" if self.ok else "INVALID"
        text = (
            f"{self.path}: {state}: {self.n_rows} rows, {self.n_errors} errors"
            f" on {lines}, {self.n_warnings} warnings"
        )
        if self.table is not None:
            text += f"; {len(self.table)} valid rows"
        return text

    def to_dict(self) -> dict:
        return {
            "path": str(self.path),
            "ok": self.ok,
            "rows": self.n_rows,
            "valid_rows": None if self.table is None else len(self.table),
            "fatal": self.fatal,
            "counts": self.counts(),
            "omitted": self.omitted,
            "errors": [p.to_dict() for p in self.errors],
            "warnings": [p.to_dict() for p in self.warnings],
        }
