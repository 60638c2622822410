"""The BOP modes' reading of result files, without the toolkit (its own verdicts on the same
kinds of files: tests/conformance/test_bop_acceptance.py).

On the LM-O-like tree of the conformance suite: rows the toolkit ignores are one warning
with their count (and one error in the default mode, naming the flags and the dataset's
ids); a file for another split is one error naming the registered splits that hold its
images; the validator's wording for an object that is present but not a target; the
dataset rules taken from a BOP-named file; the CLIs' flags.
"""

from __future__ import annotations

import gzip
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

from tests.conformance.trees import estimates, lmo_like_tree
from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.evaluation import score_results
from u6d_bench.results import validate_file
from u6d_bench.results.toolkit_rules import KIND as REJECTS

HEADER = "scene_id,im_id,obj_id,score,R,t,time"


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bopmode")
    lmo_like_tree(tmp / "u6dlmo")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = build_bundle(open_dataset("bop", tmp / "u6dlmo"), tmp / "full.u6d",
                            with_depth=False)
        s2 = build_bundle(open_dataset("bop", tmp / "u6dlmo", scenes=[2]), tmp / "s2.u6d",
                          with_depth=False, name="u6dlmo-s2")
    lines = estimates(tmp / "u6dlmo")
    return {"tmp": tmp, "full": full, "s2": s2, "lines": lines}


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def _frames(n=30):
    return [f"2,{im},1,0.5,1 0 0 0 1 0 0 0 1,0 0 700,0.3" for im in range(4, 4 + n)]


def test_rows_outside_the_targets_one_verdict_each_mode(tree, tmp_path):
    path = _write(tmp_path / "m_u6dlmo-test.csv", tree["lines"] + _frames(30))
    default = validate_file(path, bundle=tree["full"])
    errs = [q for q in default.errors if q.kind == "unknown_image"]
    assert len(default.errors) == len(errs) == 1  # one verdict, not one per line
    assert errs[0].message.startswith("30 rows are for images outside the split's targets: "
                                      "first (scene_id, im_id) (2, 4), (2, 5), (2, 6)")
    assert "--skip-invalid-rows or --bop19" in errs[0].fix
    assert "BOP ids" in errs[0].fix and "GraspNet" not in errs[0].fix
    bop = validate_file(path, bundle=tree["full"], bop=True)
    assert bop.ok
    warned = [q for q in bop.warnings if q.kind == "unknown_image"]
    assert len(warned) == 1 and warned[0].message.startswith("30 rows are for images")
    # the BOP protocols get every row, the default metrics the rows of the split
    assert len(bop.bop_table) == len(tree["lines"]) - 1 + 30
    assert len(bop.table) == len(tree["lines"]) - 1
    scores = score_results(path, tree["full"], metrics=["ADD"], bop19=True, vsd=False)
    assert scores["results"]["rows_not_in_default_metrics"] == 30
    assert scores["results"]["dropped_invalid_rows"] == 0
    base = score_results(_write(tmp_path / "b_u6dlmo-test.csv", tree["lines"]), tree["full"],
                         metrics=["ADD"], bop19=True, vsd=False)
    assert scores["metrics"]["ADD"] == base["metrics"]["ADD"]  # the same kept rows


def test_a_file_for_another_split_is_one_error_naming_the_splits(tree, tmp_path, monkeypatch):
    from u6d_bench.datasets.store import register_bundle, splits_holding

    monkeypatch.setenv("U6D_DATA", str(tmp_path / "data"))
    register_bundle(tree["full"].path)
    register_bundle(tree["s2"].path)
    scene3 = [ln for ln in tree["lines"][1:] if ln.startswith("3,")]
    path = _write(tmp_path / "x.csv", [HEADER, *scene3])
    rep = validate_file(path, bundle=tree["s2"],
                        suggest_splits=lambda k: splits_holding(k, exclude=tree["s2"]))
    assert [q.kind for q in rep.errors] == ["wrong_split"]
    msg = rep.errors[0].message
    assert msg.startswith("this file is not for split 'u6dlmo-s2'")
    assert "it may be for 'u6dlmo-test'" in msg and "the file's scenes: 3" in msg


def test_object_present_but_not_a_target_is_not_called_absent(tree, tmp_path):
    # scene 2 image 1: object 10 only at visibility 0.08, so not a target (LAYOUT)
    path = _write(tmp_path / "v.csv", [HEADER, "2,1,10,0.9,1 0 0 0 1 0 0 0 1,0 0 700,0.1"])
    rep = validate_file(path, bundle=tree["full"])
    kinds = [q.kind for q in rep.warnings]
    assert "object_not_target" in kinds and "object_not_in_image" not in kinds
    w = rep.warnings[kinds.index("object_not_target")]
    assert "BOP24 matches it to that GT and ignores the match" in w.message
    # an object really absent from the image keeps the old wording
    path = _write(tmp_path / "a.csv", [HEADER, "2,1,1,0.9,1 0 0 0 1 0 0 0 1,0 0 700,0.1"])
    assert [q.kind for q in validate_file(path, bundle=tree["full"]).warnings] == [
        "object_not_in_image"]


@pytest.mark.parametrize("name, rule", [("m_itodd-test.csv", "itodd"),
                                        ("m_xyzibd-test.csv", "xyzibd"),
                                        ("results.csv", "u6dlmo")])
def test_dataset_rules_from_a_bop_named_file(tree, tmp_path, name, rule):
    path = _write(tmp_path / name, tree["lines"])
    s = score_results(path, tree["full"], metrics=["ADD"], bop19=True, bop24=True, vsd=False)
    for p in ("bop19", "bop24"):
        assert s[p]["dataset_rules"]["dataset"] == rule
        assert s[p]["dataset_rules"]["from"] == ("bundle" if name == "results.csv"
                                                 else "result file name")
    assert s["bop24"]["max_estimates_per_image"] == (200 if rule == "xyzibd" else 100)


def test_toolkit_rejections_each_said_once(tree, tmp_path):
    body = tree["lines"][1:]
    cases = {
        "blank": "\n".join([HEADER, *body]) + "\n\n",
        "floatid": "\n".join([HEADER, body[0].replace(",", ".0,", 1), *body[1:]]) + "\n",
        "order": "\n".join(["im_id,scene_id,obj_id,score,R,t,time"]
                           + [",".join([r.split(",")[1], r.split(",")[0], *r.split(",")[2:]])
                              for r in body]) + "\n",
        "empty": HEADER + "\n",
    }
    for name, text in cases.items():
        path = tmp_path / f"{name}.csv"
        path.write_text(text)
        rep = validate_file(path, bundle=tree["full"], bop=True)
        assert len([w for w in rep.warnings if w.kind == REJECTS]) == 1, (name, rep.format())
        assert not [w for w in validate_file(path, bundle=tree["full"]).warnings
                    if w.kind == REJECTS]  # only in the BOP modes
    gz = tmp_path / "g.csv.gz"
    gz.write_bytes(gzip.compress(("\n".join(tree["lines"]) + "\n").encode()))
    rep = validate_file(gz, bundle=tree["full"], bop=True)
    assert [w.kind for w in rep.warnings if w.kind == REJECTS] == [REJECTS]
    ok = _write(tmp_path / "ok.csv", tree["lines"])
    assert not [w for w in validate_file(ok, bundle=tree["full"], bop=True).warnings
                if w.kind == REJECTS]


def test_cli_validate_bop_and_eval_bop19(tree, tmp_path):
    from u6d_bench.cli.eval import main as eval_main
    from u6d_bench.cli.validate import main as validate_main

    path = _write(tmp_path / "m_u6dlmo-test.csv", tree["lines"] + _frames(12) + [""])
    bundle = str(tree["full"].path)
    r = CliRunner().invoke(validate_main, [str(path), "--bundle", bundle])
    assert r.exit_code == 1 and r.output.count("rows are for images outside") == 1
    r = CliRunner().invoke(validate_main, [str(path), "--bundle", bundle, "--bop"])
    assert r.exit_code == 0, r.output
    assert "12 rows are for images outside the split's targets (ignored" in r.output
    assert "fails on blank lines" in r.output  # what the official scripts would reject
    r = CliRunner().invoke(eval_main, [str(path), "--bundle", bundle, "--bop19", "--no-vsd",
                                       "--metrics", "ADD", "--no-plots", "--out",
                                       str(tmp_path / "ev")])
    assert r.exit_code == 0, r.output
    assert "12 rows are for images outside" in r.output
    r = CliRunner().invoke(eval_main, [str(path), "--bundle", bundle, "--metrics", "ADD",
                                       "--no-plots", "--out", str(tmp_path / "ev2")])
    assert r.exit_code == 1 and "--skip-invalid-rows or --bop19" in r.output


def test_placeholder_rows_scored_in_bop_modes_left_out_of_the_default_metrics(tree, tmp_path):
    zero = "2,0,11,0.99,0 0 0 0 0 0 0 0 0,0 0 700,0.2"
    refl = "2,0,11,0.98,-1 0 0 0 -1 0 0 0 -1,0 0 700,0.2"
    nan_t = "2,0,11,0.97,1 0 0 0 1 0 0 0 1,nan 0 700,0.2"
    t0 = [ln for ln in tree["lines"][1:] if ln.startswith("2,0,")][0].rsplit(",", 1)[1]
    rows = [r.rsplit(",", 1)[0] + "," + t0 for r in (zero, refl, nan_t)]
    path = _write(tmp_path / "p.csv", tree["lines"] + rows)
    assert not validate_file(path, bundle=tree["full"]).ok  # the default rules refuse
    rep = validate_file(path, bundle=tree["full"], bop=True)
    assert rep.ok, rep.format()
    kinds = {w.kind: w.message for w in rep.warnings}
    for kind in ("not_rotation", "reflection", "not_finite"):
        assert kind in kinds and "left out of the default metrics (1 rows)" in kinds[kind]
    assert len(rep.bop_table) == len(rep.table) + 3
    assert np.isnan(rep.bop_table.t_mm).any()  # as written: the toolkit's errors are NaN
