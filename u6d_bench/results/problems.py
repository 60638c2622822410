"""What validation finds: one :class:`Problem` per finding, gathered in a report."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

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

    def format(self, path: str | Path | None = None) -> str:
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

    @property
    def ok(self) -> bool:
        """No errors (warnings allowed)."""
        return not self.errors

    @property
    def invalid_lines(self) -> list[int]:
        """Distinct lines that have at least one error."""
        return sorted({p.line for p in self.errors})

    def counts(self) -> dict[str, int]:
        """Number of findings per check kind."""
        return dict(Counter(p.kind for p in self.errors + self.warnings))

    def format(self, max_per_kind: int | None = 20) -> str:
        """Every problem with its line, value and fix, then a summary.

        Parameters
        ----------
        max_per_kind : int or None
            Show at most this many findings of one kind (the summary still counts all);
            None shows everything.
        """
        out: list[str] = []
        shown: Counter[str] = Counter()
        hidden: Counter[str] = Counter()
        for p in sorted(self.errors + self.warnings, key=lambda p: (p.line, p.severity)):
            if max_per_kind is not None and shown[p.kind] >= max_per_kind:
                hidden[p.kind] += 1
                continue
            shown[p.kind] += 1
            out.append(p.format(self.path))
        for kind, n in sorted(hidden.items()):
            out.append(f"... and {n} more '{kind}' findings (use --all to list them)")
        out.append(self.summary())
        return "\n".join(out)

    def summary(self) -> str:
        n_bad = len(self.invalid_lines)
        state = "OK" if self.ok else "INVALID"
        text = (
            f"{self.path}: {state}: {self.n_rows} rows, {len(self.errors)} errors"
            f" on {n_bad} lines, {len(self.warnings)} warnings"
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
            "errors": [p.to_dict() for p in self.errors],
            "warnings": [p.to_dict() for p in self.warnings],
        }
