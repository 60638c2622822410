"""A metric added at run time (one function + one catalogue entry) reaches every place
that lists metrics: ``u6d-eval --help`` and ``--metrics``, the evaluator, scores.json, the
terminal table and the leaderboard's headline metrics; removing it leaves no trace."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from u6d_bench.metrics import METRICS, MetricInfo, register_metric, unregister_metric
from u6d_bench.metrics import registry as cat


def centroid_distance(R_e, t_e, R_g, t_g, points):
    """Distance (m) between the estimated and the GT position of the points' centroid."""
    c = np.asarray(points, dtype=np.float64).mean(axis=0)
    return np.linalg.norm((R_e - R_g) @ c + (t_e - t_g), axis=1)


@pytest.fixture
def toy_metric():
    info = register_metric(
        MetricInfo("centroid", "m", False, False, (1, 2, 3, 4), "",
                   "Centroid distance; symmetry-agnostic.", aliases=("CD",),
                   leaderboard="centroid"),
        centroid_distance)
    try:
        yield info
    finally:
        unregister_metric("centroid")
    assert "centroid" not in METRICS and "CD" not in cat.ALIASES


def _help() -> str:
    from u6d_bench.cli.eval import main

    r = CliRunner().invoke(main, ["--help"], terminal_width=200)
    assert r.exit_code == 0, r.output
    return " ".join(r.output.split())


def test_help_lists_the_toy_metric_only_while_registered(toy_metric):
    text = _help()
    assert "Comma-separated: ADD, ADD-S, IADD, ACPD, MCPD, MSSD, MSPD, RE, TE, CENTROID " \
           "(or a variant: iadd_sampled30, mssd_exact, mspd_exact)." in text
    assert "[default: ADD,ADD-S,IADD,ACPD]" in text


def test_help_without_the_toy_metric():
    assert "TE (or a variant:" in _help() and "CENTROID" not in _help()


def test_the_report_has_the_toy_metric(toy_metric):
    from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    from u6d_bench.evaluation import evaluate
    from u6d_bench.evaluation.report import format_table, scores_json

    ev = evaluate(toy_bundle(), toy_estimates(), metrics=["ADD", "cd"])
    s = json.loads(scores_json(ev.scores))
    assert s["options"]["metrics"] == ["ADD", "CENTROID"]
    m = s["metrics"]["CENTROID"]
    assert m["key"] == "centroid" and m["unit"] == "m" and m["auc_kind"] == "relative"
    # a pure 1 cm translation: the centroid moves as every point does, so = ADD
    assert m["auc_pooled"] == pytest.approx(s["metrics"]["ADD"]["auc_pooled"])
    assert m["median_error"] == pytest.approx(0.01)
    assert ev.errors["centroid_mm"].round(6).tolist() == [10.0, np.inf]
    rows = {line.split()[0]: line.split()[1:] for line in format_table(ev.scores).splitlines()
            if line.strip()}
    assert rows["CENTROID"] == rows["ADD"] == [
        "44.23", "44.23", "50.0", "10.0", "10.0", "10.0-10.0", "0/0/0", "mm"]
    assert "CENTROID" in ev.aucs


def test_u6d_eval_scores_the_toy_metric(toy_metric, tmp_path, lmo_bundle):
    from u6d_bench.cli.eval import main
    from u6d_bench.records import ResultTable
    from u6d_bench.results import write_results

    gt = lmo_bundle.gt
    n = len(gt)
    write_results(tmp_path / "r.csv", ResultTable(
        scene_id=gt.scene_id, im_id=gt.im_id, obj_id=gt.obj_id, score=np.ones(n), R=gt.R,
        t_m=gt.t_m + 0.002, time_s=np.full(n, 0.1), line=np.zeros(n, np.int64)))
    r = CliRunner().invoke(main, [str(tmp_path / "r.csv"), "--bundle", str(lmo_bundle.path),
                                  "--metrics", "IADD,CD", "--no-plots", "--out",
                                  str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert any(line.startswith("CENTROID ") for line in r.output.splitlines())
    s = json.loads((tmp_path / "out" / "scores.json").read_text())
    assert list(s["metrics"]) == ["IADD", "CENTROID"]
    # every estimate 2 mm off along x, y and z
    assert s["metrics"]["CENTROID"]["median_error"] == pytest.approx(0.002 * 3 ** 0.5, abs=1e-9)
    header = (tmp_path / "out" / "errors.csv").read_text().splitlines()[0].split(",")
    assert "centroid_mm" in header and "centroid_line" in header


def test_the_leaderboard_offers_the_toy_metric(toy_metric):
    from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    from u6d_bench.evaluation import evaluate
    from u6d_bench.leaderboard import ranking, scoring

    assert list(scoring.HEADLINE) == ["iadd", "add", "adds", "acpd", "centroid"]
    assert scoring.HEADLINE["centroid"] == ("CENTROID", ("CENTROID",))
    assert scoring.metric_label("centroid") == "CENTROID"
    scores = evaluate(toy_bundle(), toy_estimates(), metrics=["IADD", "centroid"]).scores
    head = scoring.headline(scores)
    assert head["centroid"] == pytest.approx(scores["metrics"]["CENTROID"]["auc_pooled"])
    assert head["add"] is None and head["iadd"] is not None
    assert [r["obj_id"] for r in scoring.per_object(scores, "centroid")] == [1]
    # no submission column to rank by: the ranking's columns stay the stored four
    assert [c[0] for c in ranking.columns(None, [])] == ["iadd", "add", "adds", "acpd"]


def test_headline_without_the_toy_metric_is_todays():
    from u6d_bench.leaderboard import ranking, scoring

    assert dict(scoring.HEADLINE) == {
        "iadd": ("IADD", ("IADD",)), "add": ("ADD", ("ADD",)),
        "adds": ("ADD-S", ("ADD-S",)), "acpd": ("ACPD", ("ACPD",))}
    assert set(scoring.HEADLINE) <= set(ranking.COLUMN) and set(scoring.HEADLINE) <= set(
        ranking.RANK_BY)
