"""evaluate_file refuses a bad result file with InvalidResultFile, which carries the report."""

from __future__ import annotations

import pickle

import pytest

from u6d_bench.datasets.examples import toy_bundle, toy_estimates
from u6d_bench.errors import U6DError
from u6d_bench.evaluation import InvalidResultFile, evaluate_file
from u6d_bench.results import read_results, write_results

BAD_ROW = "0,1,999,0.5,1 0 0 0 1 0 0 0 1,0 0 500,0.1\n"  # object 999 is not in the split


@pytest.fixture
def bundle():
    return toy_bundle()


def _file(tmp_path, extra: str = "", name: str = "r.csv"):
    path = write_results(tmp_path / name, toy_estimates())
    if extra:
        with open(path, "a") as f:
            f.write(extra)
    return path


def test_a_bad_row_refuses_the_file_with_its_report(tmp_path, bundle):
    path = _file(tmp_path, BAD_ROW)
    with pytest.raises(InvalidResultFile) as info:
        evaluate_file(path, bundle)
    err = info.value
    assert isinstance(err, U6DError)
    assert err.reason == "invalid"
    assert err.report.path == path and not err.report.ok
    assert [p.line for p in err.report.errors] == [3]
    assert len(err.report.table) == 1  # the valid row is still there to read
    assert str(err).startswith(f"{path}:3: invalid result file: ")  # file and line
    assert "--skip-invalid-rows" in str(err)


def test_read_results_raises_the_same(tmp_path, bundle):
    path = _file(tmp_path, BAD_ROW)
    with pytest.raises(InvalidResultFile) as info:
        read_results(path, bundle=bundle)
    assert info.value.report.errors[0].line == 3


def test_a_whole_file_error_has_no_table_and_no_skip_hint(tmp_path, bundle):
    path = tmp_path / "r.csv"
    path.write_text("not,a,result,file\n1,2,3,4\n")
    with pytest.raises(InvalidResultFile) as info:
        evaluate_file(path, bundle, skip_invalid_rows=True)
    assert info.value.report.table is None
    assert "--skip-invalid-rows" not in str(info.value)


def test_skip_invalid_rows_scores_the_rest_parsing_once(tmp_path, bundle, monkeypatch):
    import u6d_bench.results.validate as validate

    calls = []
    parse = validate.parse_file
    monkeypatch.setattr(validate, "parse_file", lambda p, **kw: calls.append(p) or parse(p, **kw))
    path = _file(tmp_path, BAD_ROW)
    accepted = []
    ev = evaluate_file(path, bundle, skip_invalid_rows=True, metrics=["ADD"],
                       on_accepted=accepted.append)
    assert len(calls) == 1
    assert [r.n_rows for r in accepted] == [2]
    res = ev.scores["results"]
    assert (res["rows"], res["valid_rows"], res["dropped_invalid_rows"]) == (2, 1, 1)


def test_units_are_refused_only_when_asked(tmp_path, bundle):
    path = tmp_path / "cm.csv"  # toy_estimates' row with t in cm
    path.write_text(_file(tmp_path).read_text().replace("10.0 0.0 500.0", "1.0 0.0 50.0"))
    ev = evaluate_file(path, bundle, metrics=["ADD"])  # the library default: scored
    assert ev.scores["results"]["warnings"] >= 1
    with pytest.raises(InvalidResultFile) as info:
        evaluate_file(path, bundle, metrics=["ADD"], units_ok=False)
    assert info.value.reason == "units"
    assert info.value.line == 2 and str(path) in str(info.value)


def test_it_survives_pickling(tmp_path, bundle):
    with pytest.raises(InvalidResultFile) as info:
        evaluate_file(_file(tmp_path, BAD_ROW), bundle)
    back = pickle.loads(pickle.dumps(info.value))
    assert str(back) == str(info.value)
    assert back.report.errors == info.value.report.errors
