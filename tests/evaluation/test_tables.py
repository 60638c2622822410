"""Paper tables (``u6d-eval --table``): percent everywhere, BOP figures included, one name
per score (the terminal's), intervals in the cells with --ci, a per-object table; and the
per-object table in the terminal."""

import csv
import io
import json

import pytest
from click.testing import CliRunner

from tests.evaluation.test_figures import _noisy
from u6d_bench.cli.eval import main
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.bootstrap import (
    attach_intervals,
    resampling_for,
    resolve_block_lengths,
)
from u6d_bench.evaluation.compare import score_label
from u6d_bench.evaluation.tables import (
    format_per_object,
    headline_rows,
    headline_table,
    per_object_rows,
    per_object_table,
)
from u6d_bench.results import write_results


@pytest.fixture(scope="module")
def scored(lmo_bundle):
    """Two files on LM-O with BOP19 (no VSD) and block-bootstrap intervals."""
    kw = dict(metrics=["ADD", "IADD"], bop19=True, vsd=False)
    rs = resampling_for(lmo_bundle, 30, 0, "block:auto")
    out = {}
    for label, sigma, seed in (("ours", 0.008, 0), ("their_method", 0.012, 1)):
        ev = evaluate(lmo_bundle, _noisy(lmo_bundle, sigma, seed), **kw)
        rs = resolve_block_lengths(rs, ev)  # block:auto: on the first file, as the CLI
        attach_intervals(ev, rs)
        out[label] = ev.scores
    return out


def _cells(rows):
    return {name: cells for name, cells in rows}


def test_headline_is_percent_with_one_name_per_score_and_intervals(scored):
    labels, rows = headline_rows(scored)
    assert labels == ["ours", "their_method"]
    cells = _cells(rows)
    s = scored["ours"]
    ar = s["bop19"]["bop19_average_recall_mssd"]
    assert 0 < ar < 1  # the toolkit's fraction ...
    mssd = cells[score_label("bop19", "AR_MSSD")][0]
    assert mssd.value == pytest.approx(100 * ar)  # ... printed in percent
    iv = s["confidence_intervals"]["intervals"]["bop19"]["AR_MSSD"]
    assert (mssd.low, mssd.high) == (iv["low"], iv["high"])
    assert mssd.low <= mssd.value <= mssd.high
    auc = cells["ADD AUC"][1]
    assert auc.value == scored["their_method"]["metrics"]["ADD"]["auc_pooled"]
    assert auc.text() == (f"{auc.value:.2f} [{auc.low:.2f}, {auc.high:.2f}]")
    # every name is the terminal's (score_label), none of scores.json's keys
    assert not [n for n in cells if any(k in n for k in ("bop19_", "auc_", "recall_"))]


def test_latex_markdown_csv_render_the_same_cells(scored):
    _, rows = headline_rows(scored)
    first = rows[0][1][0]
    tex = headline_table(scored, "latex")
    assert r"\begin{tabular}{lrr}" in tex and r"\toprule" in tex
    assert r"their\_method" in tex and r"\%" not in tex.split(r"\caption")[0]
    assert first.text() in tex
    assert "unit block:auto (" in tex and "-frame blocks)" in tex  # the unit, its length
    md = headline_table(scored, "markdown")
    assert md.splitlines()[0] == "| score | ours | their_method |"
    assert md.splitlines()[1] == "|---|---:|---:|"
    assert f"| {rows[0][0]} | {first.text()} |" in md
    table = list(csv.reader(io.StringIO(headline_table(scored, "csv"))))
    assert table[0] == ["score", "ours", "ours low", "ours high", "their_method",
                        "their_method low", "their_method high"]
    assert table[1][0] == rows[0][0]
    assert [float(v) for v in table[1][1:4]] == pytest.approx(
        [first.value, first.low, first.high], rel=1e-5)


def test_without_ci_no_interval_columns(lmo_bundle):
    ev = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.008), metrics=["ADD"])
    table = list(csv.reader(io.StringIO(headline_table({"x": ev.scores}, "csv"))))
    assert table[0] == ["score", "x"]
    assert "[" not in headline_table({"x": ev.scores}, "markdown")


def test_per_object_table_has_every_object_and_bop_ar_in_percent(scored):
    s = scored["ours"]
    cols, rows = per_object_rows(s)
    assert cols[0] == "GT" and "ADD AUC" in cols and "AR_MSSD (BOP19)" in cols
    cells = _cells(rows)
    assert list(cells) == ["1 ape", "11 glue"]
    ape = dict(zip(cols, cells["1 ape"]))
    assert ape["GT"] == str(s["per_object"]["1"]["gt"])
    assert ape["ADD AUC"].value == s["metrics"]["ADD"]["per_object"]["1"]["auc"]
    frac = s["bop19"]["per_error"]["mssd"]["per_object"]["1"]
    assert ape["AR_MSSD (BOP19)"].value == pytest.approx(100 * frac)
    md = per_object_table(s, "ours", "markdown")
    assert sum(line.startswith("| ") for line in md.splitlines()) == 3  # header, 2 objects
    text = format_per_object(s)
    assert text.startswith("Per object (percent):") and "glue" in text
    assert max(len(line) for line in text.splitlines()) <= 100


def test_per_object_cells_carry_their_intervals(scored, lmo_bundle):
    """Each object's AUC and recall, resampled as the ratio over that object's instances:
    the estimates are the per-object scores, the cells show the intervals; the BOP19 ARs
    per object have none (said in per_object_rows)."""
    s = scored["ours"]
    per = s["confidence_intervals"]["per_object"]
    for m in ("ADD", "IADD"):
        for o, entry in s["metrics"][m]["per_object"].items():
            iv = per[m]["auc"][o]
            assert iv["estimate"] == pytest.approx(entry["auc"], abs=1e-9)
            assert iv["low"] <= iv["estimate"] <= iv["high"]
            assert per[m]["recall_0.1d"][o]["estimate"] == pytest.approx(
                entry["recall_0.1d"], abs=1e-9)
    cols, rows = per_object_rows(s)
    ape = dict(zip(cols, _cells(rows)["1 ape"]))
    assert (ape["ADD AUC"].low, ape["ADD AUC"].high) == (per["ADD"]["auc"]["1"]["low"],
                                                         per["ADD"]["auc"]["1"]["high"])
    assert ape["AR_MSSD (BOP19)"].low is None
    assert "[" in per_object_table(s, "ours", "latex")
    # per-object intervals are not tested in pairs: the Holm family stays the scores'
    from u6d_bench.evaluation.bootstrap import attach_intervals, paired_test
    from u6d_bench.evaluation.resampling import resampling_for

    kw = dict(metrics=["ADD"], bop19=False)
    a = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.008, 0), **kw)
    b = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.012, 1), **kw)
    res = resampling_for(lmo_bundle, 30, 0, "image")
    test = paired_test(attach_intervals(b, res), attach_intervals(a, res), res)
    assert set(test["differences"]["ADD"]) == {"auc_pooled", "auc_mean_per_object",
                                               "recall_0.1d"}


def test_cli_writes_the_tables_and_prints_the_per_object_table(lmo_bundle, tmp_path):
    a, b = tmp_path / "ours.csv", tmp_path / "theirs.csv"
    write_results(a, _noisy(lmo_bundle, 0.008, 0))
    write_results(b, _noisy(lmo_bundle, 0.012, 1))
    run = CliRunner().invoke
    r = run(main, [str(a), "--bundle", str(lmo_bundle.path), "--metrics", "ADD,IADD",
                   "--table", "latex", "--figure-format", "svg", "--dpi", "60",
                   "--out", str(tmp_path / "one")])
    assert r.exit_code == 0, r.output
    assert "Per object (percent):" in r.output
    one = tmp_path / "one"
    assert (one / "table.tex").read_text().startswith(r"\begin{table}")
    assert r"1 ape" in (one / "per_object_table.tex").read_text()
    assert (one / "curves.svg").is_file() and not list(one.glob("*.png"))
    r = run(main, [str(a), str(b), "--bundle", str(lmo_bundle.path), "--metrics", "ADD",
                   "--table", "csv", "--ci", "--ci-resamples", "20", "--no-plots",
                   "--out", str(tmp_path / "two")])
    assert r.exit_code == 0, r.output
    two = tmp_path / "two"
    header = (two / "comparison_table.csv").read_text().splitlines()[0]
    assert header == "score,ours,ours low,ours high,theirs,theirs low,theirs high"
    assert (two / "ours" / "per_object_table.csv").is_file()
    doc = json.loads((two / "comparison.json").read_text())
    assert doc["ours"]["confidence_intervals"]["unit"] == "sn"  # LM-O's default
