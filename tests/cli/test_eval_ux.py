"""u6d-eval for a researcher: several files, labels, units, stale outputs, umask, plots, --ci."""

import dataclasses
import json
import os

import numpy as np
import pytest
from click.testing import CliRunner

from tests.evaluation.lmo import gt_results
from u6d_bench.cli.eval import main
from u6d_bench.evaluation import evaluate, write_report
from u6d_bench.evaluation.compare import fit_table, format_comparison, short_labels
from u6d_bench.evaluation.figures import per_object_layout, per_object_values
from u6d_bench.evaluation.report import format_table
from u6d_bench.results import write_results
from u6d_bench.symmetry.spec import SymmetrySpec


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _noisy(bundle, sigma, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    r = gt_results(bundle)
    return dataclasses.replace(r, t_m=(r.t_m + rng.normal(size=r.t_m.shape) * sigma) * scale)


@pytest.fixture(scope="module")
def files(tmp_path_factory, lmo_bundle):
    d = tmp_path_factory.mktemp("ux")
    write_results(d / "cosypose-eccv20-synt+real-icp-1viewrefine_lmo-test.csv",
                  _noisy(lmo_bundle, 0.004))
    write_results(d / "dbscan-icp_lmo-test.csv", _noisy(lmo_bundle, 0.012, 1))
    write_results(d / "centimetres.csv", _noisy(lmo_bundle, 0.004, scale=0.1))
    lines = (d / "dbscan-icp_lmo-test.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",", ",,", 1)
    (d / "bad.csv").write_text("\n".join(lines) + "\n")
    return d


def test_every_valid_file_is_scored_and_the_invalid_ones_listed(files, lmo_bundle):
    out = files / "cmp"
    a, b = files / "cosypose-eccv20-synt+real-icp-1viewrefine_lmo-test.csv", files / "bad.csv"
    c = files / "dbscan-icp_lmo-test.csv"
    r = run(b, a, c, "--bundle", lmo_bundle.path, "--out", out, "--no-plots")
    assert r.exit_code == 1, r.output
    doc = json.loads((out / "comparison.json").read_text())
    assert set(doc) == {"cosypose~wrefine", "dbscan-icp"}  # short labels, not file names
    assert "1 of 3 result files not scored" in r.output and "bad.csv (invalid)" in r.output
    assert r.output.index("not scored: ") > r.output.index("matched")  # after the comparison
    r = run(a, c, "--bundle", lmo_bundle.path, "--out", out, "--no-plots",
            "--label", "ours", "--label", "baseline")
    assert r.exit_code == 0, r.output
    assert set(json.loads((out / "comparison.json").read_text())) == {"ours", "baseline"}
    r = run(a, c, "--bundle", lmo_bundle.path, "--label", "ours")
    assert r.exit_code == 2 and "1 --label for 2 result files" in r.output


def test_short_labels():
    assert short_labels(["x/cosypose_lmo-test.csv", "y/gdrnpp_lmo-test.csv.gz"]) == [
        "cosypose", "gdrnpp"]
    assert short_labels(["a/res.csv", "b/res.csv"]) == ["res-1", "res-2"]
    long = short_labels(["a_very_long_name_without_bop_layout_1.csv",
                         "a_very_long_name_without_bop_layout_2.csv"])
    assert len(set(long)) == 2 and all(len(x) <= 16 for x in long)


def test_comparison_table_fits_100_columns_for_many_files(files, lmo_bundle):
    ev = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.01), metrics=["ADD", "ADD-S", "IADD"],
                  bop19=True)
    for n in (2, 5, 12):
        text = format_comparison({f"method-number-{i:02d}": ev.scores for i in range(n)})
        assert max(len(line) for line in text.splitlines()) <= 100, n
        assert text.count("method-number-") >= n
    rows = [["x"] + [f"c{i:03d}" * 3 for i in range(40)] for _ in range(60)]
    assert max(len(line) for line in fit_table(rows)) <= 100  # neither layout fits: blocks


def test_centimetres_are_refused_unless_units_ok(files, lmo_bundle):
    f = files / "centimetres.csv"
    r = run(f, "--bundle", lmo_bundle.path, "--out", files / "cm", "--no-plots")
    assert r.exit_code == 1
    assert "centimetres" in r.output and "multiply t by 10" in r.output
    assert "--units-ok" in r.output and not (files / "cm" / "scores.json").exists()
    r = run(f, "--bundle", lmo_bundle.path, "--out", files / "cm", "--no-plots", "--units-ok")
    assert r.exit_code == 0, r.output
    s = json.loads((files / "cm" / "scores.json").read_text())
    assert s["metrics"]["ADD"]["auc_pooled"] == 0  # scored as asked: every estimate fails


def test_a_rerun_without_plots_removes_the_old_ones_and_says_so(files, lmo_bundle):
    f, out = files / "dbscan-icp_lmo-test.csv", files / "rerun"
    assert run(f, "--bundle", lmo_bundle.path, "--out", out).exit_code == 0
    assert {"curves.png", "per_object.png", "recall.png"} <= {p.name for p in out.iterdir()}
    r = run(f, "--bundle", lmo_bundle.path, "--out", out, "--no-plots")
    assert r.exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == ["errors.csv", "scores.json"]
    assert "removed from an earlier run" in r.output and "recall.png" in r.output


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_outputs_respect_the_umask(files, lmo_bundle, tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        f = tmp_path / "r.csv"
        write_results(f, _noisy(lmo_bundle, 0.01))
        r = run(f, "--bundle", lmo_bundle.path, "--out", tmp_path / "o")
        assert r.exit_code == 0, r.output
    finally:
        os.umask(old)
    for p in [f, *(tmp_path / "o").iterdir()]:
        assert p.stat().st_mode & 0o777 == mode, p


def _with_cylinder(bundle):
    o = bundle.objects[11]
    objs = dict(bundle.objects)
    objs[11] = dataclasses.replace(o, spec=SymmetrySpec.continuous([0, 0, 1.0]))
    return dataclasses.replace(bundle, objects=objs)


def test_excluded_objects_are_marked_in_plots_and_table(lmo_bundle, tmp_path):
    b = _with_cylinder(lmo_bundle)
    ev = evaluate(b, _noisy(b, 0.01), metrics=["ADD", "ACPD"])
    objs, vals, excluded = per_object_values(ev)
    assert objs == [1, 11] and excluded["ACPD"] == [11] and excluded["ADD"] == []
    assert np.isnan(vals["ACPD"][1]) and np.isfinite(vals["ADD"]).all()
    table = format_table(ev.scores)
    assert "*" in table and "ACPD: mean/obj over 1 of 2 objects (11 excluded" in table
    paths = write_report(ev, tmp_path)
    assert paths["per_object"].stat().st_size > 0


def test_per_object_figure_is_sized_for_the_objects():
    sizes = [per_object_layout(n, 4) for n in (2, 15, 30, 80)]
    length = [w * rows for w, _, rows in sizes]  # total length of the rows of bars
    assert length == sorted(length) and sizes[0][0] >= 6
    for w, h, _ in sizes:
        assert w / h <= 4.5 and w <= 24
    assert sizes[-1][2] > 1  # many objects: several rows of panels


def test_ci_intervals_are_reproducible_and_paired(files, lmo_bundle):
    a = files / "cosypose-eccv20-synt+real-icp-1viewrefine_lmo-test.csv"
    c = files / "dbscan-icp_lmo-test.csv"
    out = files / "ci"
    args = [a, c, "--bundle", lmo_bundle.path, "--out", out, "--no-plots", "--ci",
            "--ci-resamples", "200", "--seed", "3", "--metrics", "ADD,ADD-S", "--bop19", "--no-vsd"]
    r = run(*args)
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "comparison.json").read_text())
    ci = doc["cosypose~wrefine"]["confidence_intervals"]
    # LM-O is one video sequence: the default is self-normalized over its frames (with
    # block:auto's resamples for what is not a ratio score)
    assert ci["resamples"] == 200 and ci["seed"] == 3 and ci["unit"] == "sn"
    assert ci["intervals"]["ADD"]["auc_pooled"]["interval"] == "self-normalized"
    assert len(ci["block_lengths"]) == 1 and 1 <= ci["block_lengths"][0] <= 63  # n / 3
    assert ci["unit_reason"].startswith("default: 1 scene of") and "Politis" in ci["unit_reason"]
    # the lengths are chosen on the first file and kept for the other: the same resamples
    chosen = {tuple(v["confidence_intervals"]["block_lengths"]) for v in doc.values()
              if isinstance(v, dict) and "confidence_intervals" in v}
    assert chosen == {tuple(ci["block_lengths"])}
    add = ci["intervals"]["ADD"]["auc_pooled"]
    assert add["low"] < add["estimate"] < add["high"]
    assert add["estimate"] == pytest.approx(doc["cosypose~wrefine"]["metrics"]["ADD"]["auc_pooled"])
    assert "AR_MSSD" in ci["intervals"]["bop19"]
    # per object too (the per-object table's cells), ADD(-S) included
    scores = doc["cosypose~wrefine"]
    adds = ci["per_object"]["ADD(-S)"]["recall_0.1d"]
    assert set(adds) == set(scores["add_or_add_s"]["per_object"])
    for o, v in scores["add_or_add_s"]["per_object"].items():
        if v is not None:
            assert adds[o]["estimate"] == pytest.approx(v, abs=1e-9)
    test = doc["paired_tests"]["dbscan-icp - cosypose~wrefine"]["differences"]["ADD"]["auc_pooled"]
    assert test["difference"] < 0 and test["significant"]
    assert "Paired differences" in r.output and "significant" in r.output
    assert "Confidence intervals" in r.output
    assert max(len(line) for line in r.output.splitlines() if "/" not in line) <= 100
    run(*args)
    assert json.loads((out / "comparison.json").read_text()) == doc  # seeded
