"""Validation costs bounded work per file (issue 23: H4, M3).

- H4: a 15 KB gzip of a header and 8,000,000 one-token lines held a server thread for
  113 s and grew it by 5.8 GB: a Problem was kept for every line. With ``max_problems``
  the first N of each severity are kept and the rest counted, the lines are parsed a
  chunk at a time, and memory does not grow with the number of bad lines (measured with
  tracemalloc, not time); past ``deadline`` the checks stop and say so.
- M3: a header of 2,000,000 columns cost 81 s of CPU (difflib for every unexpected
  column): more than 64 columns are refused at once, difflib runs only for a few.
- Chunked parsing equals parsing the whole file at once (differential, on the corpus of
  malformed files and a mixed file, with chunks of 3 lines).
"""

from __future__ import annotations

import gzip
import json
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from u6d_bench.results import parse, validate_file

HEADER = "scene_id,im_id,obj_id,score,R,t,time\n"
GOOD = "1,0,1,0.9,1 0 0 0 1 0 0 0 1,10 20 300,0.1\n"
CORPUS = Path(__file__).resolve().parent.parent / "data" / "bad_results"


def _one_token_lines(path: Path, n: int) -> Path:
    path.write_bytes(gzip.compress((HEADER + "1\n" * n).encode(), mtime=0))
    return path


def _peak(fn) -> tuple[object, int]:
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_h4_problems_are_capped_and_memory_does_not_grow_per_bad_line(tmp_path, monkeypatch):
    # both sizes span several chunks, so the difference is per line, not per chunk; a
    # first call imports what validation imports lazily (not counted in either peak)
    monkeypatch.setattr(parse, "CHUNK_LINES", 4096)
    validate_file(_one_token_lines(tmp_path / "warm.csv.gz", 1000), max_problems=100)
    small, big = 20_000, 100_000
    peaks = {}
    for n in (small, big):
        f = _one_token_lines(tmp_path / f"h4-{n}.csv.gz", n)
        report, peaks[n] = _peak(lambda f=f: validate_file(f, max_problems=100))
        assert not report.ok
        assert len(report.errors) == 100  # the first 100 by line ...
        assert [p.line for p in report.errors] == list(range(2, 102))
        assert report.n_errors == n  # ... and the count of all
        assert report.omitted == {"error": {"field_count": n - 100}}
        assert report.counts() == {"field_count": n}
        text = report.format()
        assert f"{n - 100} more findings not kept" in text and f"{n} errors" in text
    per_line = (peaks[big] - peaks[small]) / (big - small)
    # the file's own text is ~6 bytes a line at the peak (inflated, joined, decoded);
    # a kept Problem was ~730
    assert per_line < 40, f"{per_line:.0f} bytes of peak memory per bad line"


def test_h4_without_a_cap_everything_is_listed(tmp_path):
    f = _one_token_lines(tmp_path / "h4.csv.gz", 3000)
    report = validate_file(f)
    assert len(report.errors) == 3000 and report.omitted == {}


def test_h4_the_cap_keeps_the_first_findings_by_line_across_kinds(tmp_path):
    """Kinds are checked one after another; the kept ones are still the first by line."""
    rows = [GOOD.replace("1,0,1,0.9", f"1,{i},1,0.9") for i in range(400)]
    for i in range(0, 400, 7):  # a NaN score every 7th row, a negative time every 5th
        rows[i] = rows[i].replace(",0.9,", ",nan,")
    for i in range(3, 400, 5):
        rows[i] = rows[i].replace(",0.1\n", ",-5\n")
    f = tmp_path / "mixed.csv"
    f.write_text(HEADER + "".join(rows))
    full = validate_file(f)
    capped = validate_file(f, max_problems=10)
    assert capped.errors == full.errors[:10]
    assert capped.n_errors == len(full.errors) and capped.counts() == full.counts()


def test_h4_validation_stops_at_its_deadline_and_says_so(tmp_path):
    f = _one_token_lines(tmp_path / "h4.csv.gz", 5000)
    report = validate_file(f, max_problems=100, deadline=time.monotonic() - 1.0)
    assert report.fatal and not report.ok and report.table is None
    stop = [p for p in report.errors if p.kind == "deadline"]
    assert stop and "stopped at line 2" in stop[0].message and "time limit" in stop[0].message


def test_h4_a_stop_at_the_deadline_late_in_the_file_is_still_said(tmp_path, monkeypatch):
    """The kept errors are the first 100 by line; the deadline's error (far down the
    file) is kept as well, or the report would not say that the checks stopped. The
    clock is faked: it passes the deadline after the 4th chunk."""
    f = _one_token_lines(tmp_path / "h4.csv.gz", 2000)
    monkeypatch.setattr(parse, "CHUNK_LINES", 300)
    calls = [0]

    def clock() -> float:
        calls[0] += 1
        return 0.0 if calls[0] <= 4 else 10.0

    monkeypatch.setattr(parse.time, "monotonic", clock)
    report = validate_file(f, max_problems=100, deadline=1.0)
    assert report.fatal and len(report.errors) == 100
    stop = report.errors[-1]
    assert stop.kind == "deadline" and stop.line > 1000, stop
    assert f"stopped at line {stop.line}" in stop.message
    assert [p.line for p in report.errors[:-1]] == list(range(2, 101))
    assert report.n_errors == stop.line - 2 + 1  # the lines checked, and the stop


def test_h4_quoted_lines_cost_no_python_string_per_line(tmp_path, monkeypatch):
    """Quoted fields are unquoted a chunk at a time: before, every line of a file with a
    quote became a Python string (60 bytes a line of ``"1"``: a 200 MB upload, 3 GB)."""
    monkeypatch.setattr(parse, "CHUNK_LINES", 4096)
    parse.parse_text(HEADER + '"1"\n' * 1000, max_problems=100)  # lazy imports
    peaks = {}
    for n in (20_000, 100_000):
        text = HEADER + '"1"\n' * n
        out, peaks[n] = _peak(lambda text=text: parse.parse_text(text, max_problems=100))
        assert out.problems.omitted[("error", "field_count")] == n - 100
        assert [p.kind for p in out.problems if p.severity == "warning"] == ["quoted_fields"]
        assert f"{n} line(s) have quoted fields" in [
            p.message for p in out.problems if p.kind == "quoted_fields"][0]
    per_line = (peaks[100_000] - peaks[20_000]) / 80_000
    assert per_line < 25, f"{per_line:.0f} bytes of peak memory per quoted line"


def test_h4_unquoting_stops_at_the_deadline(tmp_path):
    f = tmp_path / "q.csv"
    f.write_text(HEADER + '"1","0","1","0.9","1 0 0 0 1 0 0 0 1","1 2 3","0.1"\n' * 50)
    report = validate_file(f, max_problems=100, deadline=time.monotonic() - 1.0)
    assert report.fatal and [p.kind for p in report.errors] == ["deadline"]


# ------------------------------------------------------------------ M3
def _count_difflib(monkeypatch) -> list[int]:
    calls = [0]
    real = parse.difflib.get_close_matches

    def counted(*a, **k):
        calls[0] += 1
        return real(*a, **k)

    monkeypatch.setattr(parse.difflib, "get_close_matches", counted)
    return calls


def test_m3_a_huge_header_is_refused_before_any_column_check(tmp_path, monkeypatch):
    calls = _count_difflib(monkeypatch)
    f = tmp_path / "wide.csv"
    f.write_text(",".join(f"c{i}" for i in range(20_000)) + "\n" + GOOD)
    report = validate_file(f)
    assert calls[0] == 0
    assert report.fatal and len(report.errors) == 1
    assert "20000 comma-separated fields" in report.errors[0].message
    assert report.errors[0].line == 1 and report.errors[0].fix


def test_m3_misspellings_suggested_only_for_few_unknown_columns(tmp_path, monkeypatch):
    calls = _count_difflib(monkeypatch)
    f = tmp_path / "typo.csv"
    f.write_text("scene_id,im_id,obj_id,scroe,R,t,time\n" + GOOD)
    report = validate_file(f)
    assert any("did you mean 'score'" in p.message for p in report.errors)
    assert calls[0] == 1
    f.write_text(HEADER.strip() + "," + ",".join(f"x{i}" for i in range(40)) + "\n" + GOOD)
    calls[0] = 0
    report = validate_file(f)
    assert calls[0] == 0 and not report.ok
    assert sum("unexpected column" in p.message for p in report.errors) == 40


# -------------------------------------------------- chunks equal the whole
def _mixed(path: Path) -> Path:
    lines = [HEADER]
    for i in range(60):
        row = GOOD.replace("1,0,1,0.9", f"1,{i % 4},{1 + i % 2},0.9")
        if i % 11 == 3:
            row = row.replace("0.1\n", "abc\n")
        if i % 13 == 5:
            row = "1,2,3\n"
        if i % 9 == 4:
            row += "\n  \n"  # blank lines between rows
        if i % 17 == 8:
            row = row.replace(" ", "\u00a0", 1)  # an odd space: the line-by-line path
        lines.append(row)
    path.write_text("".join(lines).replace("\n", "\r\n") + "\n\n  ")
    return path


def _quoted(path: Path) -> Path:
    lines = [HEADER]
    for i in range(40):
        row = GOOD.replace("1,0,1,0.9", f"1,{i % 4},{1 + i % 2},0.9")
        if i % 3 == 0:  # whole fields quoted: unquoted with a warning
            row = ",".join(f'"{x}"' for x in row.strip().split(",")) + "\n"
        if i % 7 == 2:  # a quoted field holding a comma: left as it is (an error)
            row = row.replace("0.1\n", '"0,1"\n')
        if i % 11 == 5:
            row = row.replace("0.9", "'0.9'")  # another quote: an error that says so
        lines.append(row)
    path.write_text("".join(lines))
    return path


def _snapshot(report) -> dict:
    d = report.to_dict()
    d.pop("path")
    t = report.table
    if t is not None:
        d["table"] = {k: np.asarray(getattr(t, k)).tolist()
                      for k in ("scene_id", "im_id", "obj_id", "score", "R", "t_m", "line")}
    return d


@pytest.mark.parametrize("name", sorted(
    [p.name for p in CORPUS.iterdir() if p.name != "EXPECTED.json"] + ["<mixed>",
                                                                         "<quoted>"]))
def test_chunked_parsing_equals_one_chunk(name, tmp_path, monkeypatch):
    f = {"<mixed>": _mixed, "<quoted>": _quoted}.get(name, lambda p: CORPUS / name)(
        tmp_path / "made.csv")
    whole = _snapshot(validate_file(f))
    monkeypatch.setattr(parse, "CHUNK_LINES", 3)
    monkeypatch.setattr(parse, "CHUNK_CHARS", 64)
    chunked = _snapshot(validate_file(f))
    assert json.dumps(chunked, sort_keys=True) == json.dumps(whole, sort_keys=True)
