"""Tables for a paper: the headline scores and the per-object scores, as LaTeX, Markdown
or CSV (``u6d-eval --table``), and the per-object table for the terminal.

One convention everywhere: percent (the BOP toolkit's fractions are multiplied by 100),
one display name per score (:func:`u6d_bench.evaluation.compare.score_label`), and with
``--ci`` the 95 % interval in the cell (``84.60 [83.40, 85.80]``; CSV gives it in two
more columns, ``low`` and ``high``).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass

from u6d_bench.evaluation.compare import (
    BOP_ROWS,
    fit_table,
    score_label,
)

#: --table FORMAT -> file extension.
TABLE_FORMATS = {"latex": "tex", "markdown": "md", "csv": "csv"}


@dataclass(frozen=True)
class Cell:
    """A score in percent (None: not computed) and its interval (None: no --ci)."""

    value: float | None
    low: float | None = None
    high: float | None = None

    def text(self, nd: int = 2) -> str:
        if self.value is None or not math.isfinite(self.value):
            return "-"
        out = f"{self.value:.{nd}f}"
        if self.low is not None and self.high is not None:
            out += f" [{self.low:.{nd}f}, {self.high:.{nd}f}]"
        return out


def _interval(scores: dict, group: str, field: str) -> tuple[float | None, float | None]:
    iv = (((scores.get("confidence_intervals") or {}).get("intervals") or {})
          .get(group) or {}).get(field) or {}
    return iv.get("low"), iv.get("high")


def _per_object_interval(scores: dict, group: str, field: str, obj) -> dict:
    """The interval of a per-object cell (``confidence_intervals["per_object"]``), {}."""
    per = (scores.get("confidence_intervals") or {}).get("per_object") or {}
    return ((per.get(group) or {}).get(field) or {}).get(str(obj)) or {}


def _bop_interval_key(entry: str, key: str) -> tuple[str, str]:
    """The bootstrap's (group, field) of a BOP figure."""
    if entry == "bop19" and key.startswith("bop19_average_recall_"):
        return "bop19", "AR_" + key.rsplit("_", 1)[1].upper()
    if entry == "bop19" and key == "bop19_average_recall":
        return "bop19", "AR"
    return entry, key


def headline_rows(all_scores: Mapping[str, dict]) -> tuple[list[str], list[tuple[str, list]]]:
    """(column labels, [(score name, [Cell per file])]): every AUC (pooled, mean per
    object), recall at 0.1 d, ADD(-S) and BOP figure present in any file."""
    labels = list(all_scores)
    docs = list(all_scores.values())
    metrics = list(dict.fromkeys(m for s in docs for m in s["metrics"]))
    keys: list[tuple[str, str]] = []
    for field in ("auc_pooled", "auc_mean_per_object", "recall_0.1d"):
        keys += [(m, field) for m in metrics]
    rows = []
    for group, field in keys + [("ADD(-S)", "recall_0.1d")]:
        cells = []
        for s in docs:
            entry = (s.get("add_or_add_s") if group == "ADD(-S)"
                     else s["metrics"].get(group)) or {}
            cells.append(Cell(entry.get(field), *_interval(s, group, field)))
        if any(c.value is not None for c in cells):
            rows.append((score_label(group, field), cells))
    for entry, key, label in BOP_ROWS:
        cells = []
        for s in docs:
            v = (s.get(entry) or {}).get(key)
            cells.append(Cell(None if v is None else 100.0 * v,
                              *_interval(s, *_bop_interval_key(entry, key))))
        if any(c.value is not None for c in cells):
            rows.append((label, cells))
    return labels, rows


def per_object_rows(scores: dict) -> tuple[list[str], list[tuple[str, list]]]:
    """(column names, [(object "id name", [Cell or str per column])]): GT count, each
    metric's AUC and recall at 0.1 d, ADD(-S) and each BOP19 error's AR, per object;
    with ``--ci`` the AUCs and recalls carry their intervals (the BOP19 ARs per object
    do not: their GT rows are the BOP tables', kept without object ids)."""
    metrics = scores["metrics"]
    # (column name, (what, which) or None for the GT count)
    cols: list[tuple[str, tuple[str, str] | None]] = [("GT", None)]
    for m, e in metrics.items():
        if e.get("auc_kind") is not None:
            cols.append((score_label(m, "auc_pooled"), ("auc", m)))
    for m, e in metrics.items():
        if any("recall_0.1d" in v for v in (e.get("per_object") or {}).values()):
            cols.append((score_label(m, "recall_0.1d"), ("recall_0.1d", m)))
    if (scores.get("add_or_add_s") or {}).get("per_object"):
        cols.append((score_label("ADD(-S)", "recall_0.1d"), ("adds", "")))
    per_error = (scores.get("bop19") or {}).get("per_error") or {}
    for err in ("vsd", "mssd", "mspd"):
        if (per_error.get(err) or {}).get("per_object"):
            cols.append((score_label("bop19", f"AR_{err.upper()}"), ("bop19", err)))
    rows = []
    for o, info in scores["per_object"].items():
        cells: list = []
        for _, what in cols:
            if what is None:
                cells.append(str(info.get("gt", "")))
                continue
            kind, name = what
            iv: dict = {}
            if kind == "adds":
                v = scores["add_or_add_s"]["per_object"].get(o)
                iv = _per_object_interval(scores, "ADD(-S)", "recall_0.1d", o)
            elif kind == "bop19":
                f = per_error[name]["per_object"].get(o)
                v = None if f is None else 100.0 * f
            else:
                v = (metrics[name].get("per_object") or {}).get(o, {}).get(kind)
                iv = _per_object_interval(scores, name, kind, o)
            cells.append(Cell(v, iv.get("low"), iv.get("high")))
        rows.append((f"{o} {info.get('name', '')}".strip(), cells))
    return [c for c, _ in cols], rows


def _texts(rows) -> list[list[str]]:
    return [[name] + [c if isinstance(c, str) else c.text() for c in cells]
            for name, cells in rows]


def format_per_object(scores: dict) -> str:
    """The per-object table for the terminal (fits 100 columns)."""
    cols, rows = per_object_rows(scores)
    lines = fit_table([["object"] + cols] + _texts(rows))
    return "\n".join(["Per object (percent):"] + lines)


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$",
                  "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                  "^": r"\textasciicircum{}", "<": r"\textless{}", ">": r"\textgreater{}"}


def _tex(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def to_latex(header: list[str], rows, caption: str) -> str:
    """A booktabs ``table`` (needs ``\\usepackage{booktabs}``), numbers right-aligned."""
    body = _texts(rows)
    lines = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{l" + "r" * (len(header) - 1)
             + "}", r"\toprule", " & ".join(_tex(h) for h in header) + r" \\", r"\midrule"]
    lines += [" & ".join(_tex(c) for c in r) + r" \\" for r in body]
    lines += [r"\bottomrule", r"\end{tabular}", rf"\caption{{{_tex(caption)}}}",
              r"\end{table}"]
    return "\n".join(lines) + "\n"


def to_markdown(header: list[str], rows, caption: str) -> str:
    def esc(t: str) -> str:
        return t.replace("|", r"\|")

    lines = ["| " + " | ".join(esc(h) for h in header) + " |",
             "|" + "---|" + "---:|" * (len(header) - 1)]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in _texts(rows)]
    return "\n".join(lines + ["", caption]) + "\n"


def to_csv(header: list[str], rows, caption: str = "") -> str:
    """Plain numbers (percent, 6 significant digits); with intervals a ``low`` and a
    ``high`` column after each value column."""
    with_ci = any(not isinstance(c, str) and c.low is not None for _, cells in rows
                  for c in cells)
    out = [header[0]]
    for h in header[1:]:
        out += [h] + ([f"{h} low", f"{h} high"] if with_ci else [])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(out)

    def num(v):
        return "" if v is None or not math.isfinite(v) else f"{v:.6g}"

    for name, cells in rows:
        line = [name]
        for c in cells:
            if isinstance(c, str):
                line += [c] + (["", ""] if with_ci else [])
            else:
                line += [num(c.value)] + ([num(c.low), num(c.high)] if with_ci else [])
        w.writerow(line)
    return buf.getvalue()


RENDER = {"latex": to_latex, "markdown": to_markdown, "csv": to_csv}


def headline_caption(all_scores: Mapping[str, dict]) -> str:
    s = next(iter(all_scores.values()))
    o = s["options"]
    thr = (f"relative AUC, threshold {o['auc_factor']:g} x {o['auc_threshold'].replace('_', ' ')}"
           if o["auc"] == "relative" else
           f"absolute AUC (VOCap, max {o['max_threshold_m']:g} m)")
    ci = s.get("confidence_intervals")
    lengths = (ci or {}).get("block_lengths")
    kind = "bootstrap"
    if ci and ci["unit"] == "sn":  # the lengths are those of the mAPs' blocks only
        lengths, kind = None, "self-normalized"
    size = ("" if not lengths else f" ({lengths[0]}-frame blocks)" if len(set(lengths)) == 1
            else f" ({min(lengths)}-{max(lengths)}-frame blocks)")
    ci_text = (f"; [low, high]: {ci['level']:.0%} {kind} interval, unit {ci['unit']}{size}"
               if ci else "")
    return (f"Scores on {s['bundle']['split']}, percent ({thr}; <0.1d: recall at error "
            f"< 0.1 x diameter; mean/obj: mean of per-object AUCs{ci_text}).")


def headline_table(all_scores: Mapping[str, dict], fmt: str) -> str:
    """The headline table (scores as rows, files as columns) in ``fmt``."""
    labels, rows = headline_rows(all_scores)
    return RENDER[fmt](["score"] + labels, rows, headline_caption(all_scores))


def per_object_table(scores: dict, label: str, fmt: str) -> str:
    """The per-object table of one file in ``fmt``."""
    cols, rows = per_object_rows(scores)
    caption = (f"{label} on {scores['bundle']['split']}, per object, percent "
               "(AUC, recall at error < 0.1 x diameter, BOP19 AR).")
    return RENDER[fmt](["object"] + cols, rows, caption)
