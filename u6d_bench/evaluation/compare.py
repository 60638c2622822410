"""Several result files side by side: short labels, a table that fits the terminal, tests.

* :func:`short_labels`: a short unique name per file (BOP's ``METHOD_DATASET-SPLIT.csv``
  gives ``METHOD``; long names are cut in the middle; clashes are numbered).
* :func:`format_comparison`: one cell per (score, file); laid out with scores as rows
  and files as columns when that fits ``width`` (default 100) columns, else transposed
  (files as rows), else split into blocks of columns that fit.
* :func:`format_intervals`, :func:`format_paired`: the bootstrap intervals of one file and
  the paired differences between files (:mod:`u6d_bench.evaluation.bootstrap`).
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

#: Longest default label (characters).
MAX_LABEL = 16
#: Terminal width the tables fit.
WIDTH = 100
#: BOP's METHOD_DATASET-SPLIT, optionally with the BOP website's _UUID (hex and dashes).
_BOP_NAME = re.compile(r"^([^_]+)_([A-Za-z0-9]+(?:-[A-Za-z0-9]+)*)"
                       r"(?:_[0-9a-fA-F]{8}(?:-[0-9a-fA-F]{4}){3}-[0-9a-fA-F]{12})?$")


def file_stem(path: str | Path) -> str:
    """The file name without ``.csv``, ``.csv.gz`` or ``.gz``."""
    name = Path(path).name
    for suffix in (".csv.gz", ".gz", ".csv"):
        if name.endswith(suffix):
            return name[: -len(suffix)] or name
    return Path(path).stem


def _cut(name: str, n: int) -> str:
    if len(name) <= n:
        return name
    head = n // 2
    return name[:head] + "~" + name[len(name) - (n - 1 - head):]


def short_labels(paths: Sequence[str | Path], max_len: int = MAX_LABEL) -> list[str]:
    """A short unique label per result file.

    BOP result files are named ``METHOD_DATASET-SPLIT.csv`` (the BOP website's downloads
    ``METHOD_DATASET-SPLIT_UUID.csv``): the method is the label. Names
    longer than ``max_len`` are cut in the middle (``cosypose~refine``); labels that still
    clash get ``-1``, ``-2``, ... in file order.
    """
    stems = [file_stem(p) for p in paths]
    methods = []
    for s in stems:
        m = _BOP_NAME.match(s)
        methods.append(m.group(1) if m else s)
    if len(set(methods)) < len(methods):  # same method twice: the whole stems say more
        methods = stems
    labels = [_cut(m, max_len) for m in methods]
    if len(set(labels)) < len(labels):
        seen: dict[str, int] = {}
        for lab in labels:
            seen[lab] = seen.get(lab, 0) + 1
        counter: dict[str, int] = {}
        out = []
        for lab in labels:
            if seen[lab] > 1:
                counter[lab] = counter.get(lab, 0) + 1
                lab = _cut(lab, max_len - 3) + f"-{counter[lab]}"
            out.append(lab)
        labels = out
    return labels


def _fmt(v, nd: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def _render(rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                       enumerate(zip(r, widths))).rstrip() for r in rows]
    lines.insert(1, "-" * max(len(line) for line in lines))
    return lines


def fit_table(rows: list[list[str]], width: int = WIDTH) -> list[str]:
    """Lines of ``rows`` (first row = header, first column = row names) within ``width``:
    as given, else transposed, else in blocks of columns (row names repeated)."""
    for cand in (rows, [list(c) for c in zip(*rows)]):
        lines = _render(cand)
        if max(len(line) for line in lines) <= width:
            return lines
    # Neither fits: the layout with fewer columns, cut into blocks of columns.
    cand = min((rows, [list(c) for c in zip(*rows)]), key=lambda r: len(r[0]))
    widths = [max(len(r[i]) for r in cand) for i in range(len(cand[0]))]
    blocks: list[list[int]] = []
    cur: list[int] = []
    used = widths[0]
    for j in range(1, len(widths)):
        if cur and used + 2 + widths[j] > width:
            blocks.append(cur)
            cur, used = [], widths[0]
        cur.append(j)
        used += 2 + widths[j]
    blocks.append(cur)
    out: list[str] = []
    for b in blocks:
        if out:
            out.append("")
        out += _render([[r[0]] + [r[j] for j in b] for r in cand])
    return out


def comparison_rows(all_scores: Mapping[str, dict]) -> list[list[str]]:
    """Scores as rows, files as columns: the cells of :func:`format_comparison`."""
    from u6d_bench.evaluation.scores import Scores

    typed = {lab: Scores.from_json(s) for lab, s in all_scores.items()}
    labels = list(typed)
    metrics = list(dict.fromkeys(m for s in typed.values() for m in s.metrics))
    rows = [["score"] + labels]
    for m in metrics:
        cells = []
        for s in typed.values():
            e = s.metrics.get(m)
            cells.append("-" if e is None or e.auc_pooled is None else
                         f"{e.auc_pooled:.2f} ({e.auc_mean_per_object:.2f})")
        if any(c != "-" for c in cells):
            rows.append([f"{m} AUC"] + cells)
    for m in metrics:
        cells = [_fmt(s.metrics[m].other.get("recall_0.1d") if m in s.metrics else None)
                 for s in typed.values()]
        if any(c != "-" for c in cells):
            rows.append([f"{m} <0.1d"] + cells)
    adds = [s.other.get("add_or_add_s", {}).get("recall_0.1d") for s in typed.values()]
    if any(v is not None for v in adds):
        rows.append(["ADD(-S) <0.1d"] + [_fmt(v) for v in adds])
    rows.extend(bop_rows(all_scores))
    for k in ("matched", "missing", "extra"):
        rows.append([k] + [str(getattr(s.counts, k)) for s in typed.values()])
    return rows


def format_comparison(all_scores: Mapping[str, dict], width: int = WIDTH) -> str:
    """Several result files side by side within ``width`` columns."""
    lines = fit_table(comparison_rows(all_scores), width)
    lines.append("AUC: pooled (mean of per-object AUCs), percent; <0.1d: recall at "
                 "error < 0.1 x diameter")
    return "\n".join(lines)


_FIELD_NAMES = {"auc_pooled": "AUC", "auc_mean_per_object": "AUC mean/obj",
                "recall_0.1d": "<0.1d"}


def score_label(group: str, field: str) -> str:
    """The one display name of a score in every table (terminal, --table, intervals).

    ``(metric, "auc_pooled")`` -> ``ADD AUC``, ``(metric, "auc_mean_per_object")`` ->
    ``ADD AUC mean/obj``, ``(metric, "recall_0.1d")`` -> ``ADD <0.1d``; BOP figures as
    :data:`BOP_ROWS` (``AR_MSSD (BOP19)``, ``mAP_MSSD (BOP24)``). scores.json keeps its
    keys (``bop24_mAP_mssd``, ...): they are the toolkit's own names.
    """
    if group in ("bop19", "bop24"):
        key = (f"bop19_average_recall_{field[3:].lower()}"
               if group == "bop19" and field.startswith("AR_") else field)
        return BOP_LABELS.get(key, f"{field} ({group.upper()})")
    return f"{group} {_FIELD_NAMES.get(field, field)}"


def unit_line(block: dict) -> str:
    """The resampling unit and why, for the line under an interval table."""
    from u6d_bench.evaluation.bootstrap import parse_ci_unit

    unit = parse_ci_unit(block.get("unit", "image"))
    n_sc = block.get("scenes")
    size = unit[6:]
    if unit == "block:auto" and block.get("block_lengths"):
        v = block["block_lengths"]
        size = str(v[0]) if len(set(v)) == 1 else f"{min(v)}-{max(v)} (per scene)"
    what = {"image": f"{block['images']} images resampled",
            "scene": f"{n_sc} scenes resampled, each with all its images",
            "sn": f"self-normalized over the frames of {n_sc} scene{'s' if n_sc != 1 else ''}"
                  f" in order ({block['images']} images)"}.get(
        unit, f"blocks of {size} consecutive frames resampled within each of {n_sc} "
              f"scene{'s' if n_sc != 1 else ''} ({block['images']} images)")
    why = block.get("unit_reason")
    return textwrap.fill(f"unit {unit}: {what}" + (f"; {why}" if why else ""), WIDTH,
                         subsequent_indent="  ")


def _method_line(block: dict, what: str) -> str:
    if block.get("unit") == "sn":
        return (f"{what} ({block['level']:.0%} self-normalized, Lobato 2001 / Shao 2010, "
                "unit sn):")
    return (f"{what} ({block['level']:.0%} percentile bootstrap, {block['resamples']} "
            f"resamples, seed {block['seed']}, unit {block.get('unit', 'image')}):")


def format_intervals(block: dict) -> str:
    """The ``confidence_intervals`` block of scores.json as a table."""
    rows = [["score", "estimate", f"{block['level']:.0%} interval"]]
    for group, fields in block["intervals"].items():
        for field, v in fields.items():
            rows.append([score_label(group, field), _fmt(v["estimate"]),
                         f"[{_fmt(v['low'])}, {_fmt(v['high'])}]"])
    return "\n".join([_method_line(block, "Confidence intervals")] + fit_table(rows)
                     + [unit_line(block)])


def _note(text: str) -> str:
    return textwrap.fill(text, WIDTH)


def _paired_cells(v: dict, block: dict) -> list[str]:
    """difference, interval, p, p (Holm), verdict of one paired score."""
    if v.get("almost_identical"):
        share = f"{100 * v['zero_share']:.0f} %"
        verdict = ("identical" if v["zero_share"] == 1.0 and v["difference"] == 0 else
                   "almost identical")
        return [f"{v['difference']:+.2f}", f"0 in {share}", "-", "-", verdict]

    def p_text(p):
        from u6d_bench.evaluation.self_normalized import MIN_P

        if p is not None and block.get("unit") == "sn" and p <= MIN_P:
            return f"<={MIN_P:.0g}"  # the end of the limit's table
        return "-" if p is None else (f"<{1 / block['resamples']:.0g}" if p == 0
                                      else f"{p:.3f}")

    holm = "p_holm" in v
    sig = v["significant_holm"] if holm else v["significant"]
    return [f"{v['difference']:+.2f}",
            f"[{v['low']:+.2f}, {v['high']:+.2f}]" if v["low"] is not None else "-",
            p_text(v["p_value"]), p_text(v.get("p_holm")) if holm else "-",
            "significant" if sig else "tie"]


def format_paired(tests: Mapping[str, dict]) -> str:
    """Paired tests ``"A - B" -> paired_test(...)`` as one table per pair."""
    out: list[str] = []
    n_tests = None
    for name, block in tests.items():
        rows = [["score", name, f"{block['level']:.0%} interval", "p", "p (Holm)", ""]]
        for group, fields in block["differences"].items():
            for field, v in fields.items():
                rows.append([score_label(group, field)] + _paired_cells(v, block))
        if out:
            out.append("")
        out.append(_method_line(block, "Paired differences"))
        out += fit_table(rows)
        out.append(unit_line(block))
        n_tests = block.get("tests", n_tests)
        if any(v.get("almost_identical") for f in block["differences"].values()
               for v in f.values()):
            out.append(_note("almost identical: the files differ in so few images that A - B is "
                       "exactly 0 in the share of resamples given; no interval or p-value "
                       "is meaningful then (not tested)"))
    level = next(iter(tests.values()))["level"] if tests else 0.95
    if n_tests:
        out.append(_note(f"{n_tests} tests at once: p (Holm) is adjusted over all of them "
                         f"(Holm's step-down); significant: p (Holm) < {1 - level:.2g}, "
                         "else tie; the intervals are not adjusted"))
    elif n_tests is None:
        out.append("significant: the interval excludes 0 (at this level); tie: it does not")
    return "\n".join(out)


#: The BOP toolkit's figures (fractions, its own names) and how tables label them.
BOP_ROWS = (
    ("bop19", "bop19_average_recall_vsd", "AR_VSD (BOP19)"),
    ("bop19", "bop19_average_recall_mssd", "AR_MSSD (BOP19)"),
    ("bop19", "bop19_average_recall_mspd", "AR_MSPD (BOP19)"),
    ("bop19", "bop19_average_recall", "AR (BOP19)"),
    ("bop24", "bop24_mAP_mssd", "mAP_MSSD (BOP24)"),
    ("bop24", "bop24_mAP_mssd_mm", "mAP_MSSD_mm (BOP24)"),
    ("bop24", "bop24_mAP_mspd", "mAP_MSPD (BOP24)"),
    ("bop24", "bop24_mAP", "mAP (BOP24)"),
    ("bop24", "bop25_mAP", "mAP (BOP25)"),
    ("bop24", "bop25_mAP_mm", "mAP_mm (BOP25)"),
)


#: The toolkit's key -> the display name.
BOP_LABELS = {key: label for _, key, label in BOP_ROWS}


def bop_values(all_scores: Mapping[str, dict]) -> list[tuple[str, str, str, list]]:
    """(entry, key, label, [percent or None per file]) of the BOP figures present (the
    toolkit stores fractions; every table shows percent)."""
    out = []
    for entry, key, label in BOP_ROWS:
        vals = [(s.get(entry) or {}).get(key) for s in all_scores.values()]
        if any(v is not None for v in vals):
            out.append((entry, key, label, [None if v is None else 100.0 * v for v in vals]))
    return out


def bop_rows(all_scores: Mapping[str, dict]) -> list[list[str]]:
    """The BOP figures as table rows, in percent like every other score."""
    return [[label] + [_fmt(v) for v in vals] for _, _, label, vals in bop_values(all_scores)]
