"""Standard CSV quoting is read and named (issue 25 §6: quoted fields got "not a number")."""

import csv
import io

import numpy as np

from u6d_bench.results import validate_file
from u6d_bench.results.parse import HEADER, parse_text

ROWS = [
    [2, 3, 1, 0.9, "1 0 0 0 1 0 0 0 1", "10.5 -3 650", 0.25],
    [2, 3, 5, 0.8, "0 -1 0 1 0 0 0 0 1", "1 2 700", 0.25],
]


def _text(quoting):
    buf = io.StringIO()
    w = csv.writer(buf, quoting=quoting, lineterminator="\n")
    w.writerow(HEADER.split(","))
    w.writerows(ROWS)
    return buf.getvalue()


def test_quoted_fields_read_as_unquoted_ones_with_a_warning(tmp_path):
    plain = parse_text(_text(csv.QUOTE_MINIMAL))
    assert not plain.problems
    for quoting in (csv.QUOTE_ALL, csv.QUOTE_NONNUMERIC):
        text = _text(quoting)
        assert '"1 0 0 0 1 0 0 0 1"' in text
        got = parse_text(text)
        for c in plain.values:
            assert np.array_equal(got.values[c], plain.values[c]), c
        assert got.line.tolist() == plain.line.tolist() == [2, 3]
        (warn,) = got.problems
        assert warn.kind == "quoted_fields" and warn.severity == "warning"
        assert "3 line(s) have quoted fields" in warn.message  # the header too
        assert "load_bop_results" in warn.fix
    path = tmp_path / "q.csv"
    path.write_text(_text(csv.QUOTE_ALL))
    report = validate_file(path)
    assert report.ok and len(report.table) == 2


def test_other_quotes_are_named(tmp_path):
    text = HEADER + "\n2,3,1,0.9,'1 0 0 0 1 0 0 0 1',10 0 650,0.2\n"
    got = parse_text(text)
    (err,) = [p for p in got.problems if p.severity == "error"]
    assert err.line == 2 and err.column == "R"
    assert "it has a quote character" in err.message and "CSV quoting" in err.fix
