"""Error analysis: accuracy per visibility / distance bin, the ADD-IADD gap, missing vs
wrong with rotation and translation errors, and the report's plot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from u6d_bench.datasets.bundle import Bundle
from u6d_bench.evaluation import evaluate, write_report
from u6d_bench.evaluation.analysis import VISIBILITY_BINS, matched_estimates
from u6d_bench.geometry.transforms import rotation_about_axis
from u6d_bench.records import GTTable, ImageTable, ObjectModel, ResultTable
from u6d_bench.symmetry.spec import SymmetrySpec

# One instance per image; visible fractions cover every bin, edges included.
VISIB = np.array([0.05, 0.1, 0.2, 0.3, 0.45, 0.5, 0.6, 0.75, 0.85, 0.9, 0.95, 1.0])


def _bundle(sym_every: int = 0, visib=VISIB) -> Bundle:
    """Box objects 1 (no symmetry) and 2 (a C2 flip about z), one instance per image."""
    g = np.linspace(-1, 1, 5)
    pts = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T * [0.06, 0.04, 0.02]
    diam = float(np.linalg.norm([0.12, 0.08, 0.04]))
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])
    objs = {1: ObjectModel(obj_id=1, name="box", points=pts, diameter_m=diam,
                           box_diagonal_m=diam),
            2: ObjectModel(obj_id=2, name="flipbox", points=pts, diameter_m=diam,
                           box_diagonal_m=diam, spec=SymmetrySpec.finite([flip]))}
    G = len(visib)
    obj = np.where((np.arange(G) % sym_every == 0) if sym_every else np.zeros(G, bool), 2, 1)
    t = np.stack([np.zeros(G), np.zeros(G), 0.5 + 0.1 * np.arange(G)], 1)
    gt = GTTable(scene_id=np.zeros(G, np.int64), im_id=np.arange(G), obj_id=obj,
                 R=np.repeat(np.eye(3)[None], G, 0), t_m=t, visib_fract=np.asarray(visib))
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    images = ImageTable(scene_id=np.zeros(G, np.int64), im_id=np.arange(G),
                        K=np.repeat(K[None], G, 0), width=np.full(G, 640),
                        height=np.full(G, 480))
    return Bundle(manifest={"split": "toy"}, objects=objs, gt=gt, images=images)


def _results(b, rows, R, t, line=None):
    n = len(rows)
    return ResultTable(scene_id=b.gt.scene_id[rows], im_id=b.gt.im_id[rows],
                       obj_id=b.gt.obj_id[rows], score=np.ones(n), R=R, t_m=t,
                       time_s=np.full(n, 0.1),
                       line=np.arange(n) + 2 if line is None else line)


def test_visibility_bins_count_and_recall_by_hand():
    b = _bundle()
    diam = b.objects[1].diameter_m
    # Instances below 0.5 visible: missing (0.05, 0.2) or off by 0.2 d (the others);
    # from 0.5 on: perfect.
    rows = np.flatnonzero(~np.isin(np.arange(len(VISIB)), [0, 2]))
    t = b.gt.t_m[rows].copy()
    t[VISIB[rows] < 0.5] += [0.2 * diam, 0, 0]
    ev = evaluate(b, _results(b, rows, b.gt.R[rows], t), metrics=["ADD", "IADD"])
    bins = ev.scores["analysis"]["visibility"]["bins"]
    assert [bn["range"] for bn in bins] == [[a, c] for a, c in
                                            zip(VISIBILITY_BINS[:-1], VISIBILITY_BINS[1:])]
    # [0, .1): 0.05 | [.1, .3): 0.1, 0.2 | [.3, .5): .3, .45 | [.5, .7): .5, .6 |
    # [.7, .9): .75, .85 | [.9, 1]: .9, .95, 1.0
    assert [bn["gt"] for bn in bins] == [1, 2, 2, 2, 2, 3]
    assert [bn["recall_adds_0.1d"] for bn in bins] == [0, 0, 0, 100, 100, 100]
    for bn in bins[3:]:
        assert bn["auc"]["ADD"] == pytest.approx(100) and bn["auc"]["IADD"] == pytest.approx(100)
    # Off by 0.2 d against a threshold of 0.5 x box diagonal (= d here): AUC 60 %.
    assert bins[2]["auc"]["ADD"] == pytest.approx(60)
    assert bins[1]["auc"]["ADD"] == pytest.approx(30)  # one missing, one at 60 %
    dist = ev.scores["analysis"]["distance"]["bins"]
    assert sum(bn["gt"] for bn in dist) == len(VISIB)
    assert dist[0]["range"][0] <= 0.5 and dist[-1]["range"][1] >= 0.5 + 0.1 * 11
    mw = ev.scores["analysis"]["missing_vs_wrong"]
    assert (mw["missing"], mw["matched"], mw["wrong"], mw["correct"]) == (2, 10, 3, 7)


def test_unknown_visibility_is_counted_not_binned():
    b = _bundle(visib=np.full(len(VISIB), np.nan))
    ev = evaluate(b, _results(b, np.arange(len(VISIB)), b.gt.R, b.gt.t_m), metrics=["ADD"])
    vis = ev.scores["analysis"]["visibility"]
    assert vis["unknown"] == len(VISIB) and all(bn["gt"] == 0 for bn in vis["bins"])


def test_re_te_quartiles_and_the_symmetry_gap():
    b = _bundle(sym_every=2)
    G = len(VISIB)
    angles = np.radians(np.arange(1, G + 1) * 5.0)  # 5, 10, ..., 60 degrees about x
    R = rotation_about_axis(np.array([1.0, 0, 0]), angles)
    shift = np.arange(1, G + 1) * 0.001  # 1 ... 12 mm
    t = b.gt.t_m + np.stack([shift, np.zeros(G), np.zeros(G)], 1)
    # The symmetric object's estimates are additionally flipped by its symmetry: IADD
    # forgives it, ADD does not.
    sym = b.gt.obj_id == 2
    R[sym] = R[sym] @ np.diag([-1.0, -1.0, 1.0])
    ev = evaluate(b, _results(b, np.arange(G), R, t), metrics=["ADD", "ADD-S", "IADD"])
    an = ev.scores["analysis"]
    mw = an["missing_vs_wrong"]
    np.testing.assert_allclose(mw["re_deg_quartiles"],
                               np.percentile(np.degrees(angles), [25, 50, 75]), atol=1e-6)
    np.testing.assert_allclose(mw["te_mm_quartiles"],
                               np.percentile(shift * 1000, [25, 50, 75]), atol=1e-6)
    gap = an["symmetry_gap"]
    assert gap["2"]["gap"] > 30 and gap["1"]["gap"] == pytest.approx(0, abs=1e-9)
    assert gap["2"]["auc_iadd"] == ev.scores["metrics"]["IADD"]["per_object"]["2"]["auc"]


def test_recall_uses_add_s_for_symmetric_objects_even_when_not_scored():
    b = _bundle(sym_every=1)  # all flipbox
    G = len(VISIB)
    R = np.repeat(np.diag([-1.0, -1.0, 1.0])[None], G, 0)  # the flip: ADD large, ADD-S 0
    ev = evaluate(b, _results(b, np.arange(G), R, b.gt.t_m), metrics=["ADD"])
    assert ev.scores["metrics"]["ADD"]["auc_pooled"] < 50
    assert ev.scores["analysis"]["missing_vs_wrong"]["correct"] == G


def test_matching_from_lines_and_from_scores_agree():
    b = _bundle()
    rows = np.arange(len(VISIB))[::2]
    res = _results(b, rows, b.gt.R[rows], b.gt.t_m[rows])
    ev = evaluate(b, res, metrics=["ADD"])
    by_line = matched_estimates(ev.errors, res)
    no_lines = _results(b, rows, b.gt.R[rows], b.gt.t_m[rows], line=np.zeros(len(rows), int))
    by_score = matched_estimates(ev.errors, no_lines)
    np.testing.assert_array_equal(by_line, by_score)
    expect = np.full(len(VISIB), -1)
    expect[rows] = np.arange(len(rows))
    np.testing.assert_array_equal(by_line, expect)


def test_evaluate_hands_its_matching_to_the_analysis(monkeypatch):
    """evaluate() gives the analysis its own matching (no second join of the results):
    the analysis equals the one recovered from errors.csv's line columns, and the
    recovery is not called."""
    import u6d_bench.evaluation.analysis as analysis

    b = _bundle(sym_every=3)
    rng = np.random.default_rng(4)
    rows = np.concatenate([np.arange(len(VISIB)), np.arange(len(VISIB))[::3]])  # doubles
    t = b.gt.t_m[rows] + rng.normal(0, 0.01, (len(rows), 3))
    res = _results(b, rows, b.gt.R[rows], t)
    calls = []
    real = analysis.matched_estimates
    monkeypatch.setattr(analysis, "matched_estimates",
                        lambda *a: calls.append(1) or real(*a))
    ev = evaluate(b, res, metrics=["ADD", "ADD-S"])
    assert calls == []
    rest = {k: v for k, v in ev.scores.items() if k != "analysis"}
    again = analysis.error_analysis(ev.errors, b, res, rest)
    assert calls == [1]
    assert json.dumps(again, sort_keys=True) == json.dumps(ev.scores["analysis"],
                                                           sort_keys=True)


def test_report_writes_the_plot_and_strict_json(tmp_path):
    b = _bundle(sym_every=3)
    rows = np.arange(len(VISIB))[1:]
    ev = evaluate(b, _results(b, rows, b.gt.R[rows], b.gt.t_m[rows] + 0.003),
                  auc="absolute", max_threshold_m=0.05)
    paths = write_report(ev, tmp_path)
    png = paths["accuracy_vs_visibility"]
    assert png.name == "accuracy_vs_visibility.png" and png.stat().st_size > 5000
    doc = json.loads((tmp_path / "scores.json").read_text())
    assert doc["analysis"]["visibility"]["bins"][0]["auc"]["ADD"] is not None
    assert doc["analysis"]["missing_vs_wrong"]["missing"] == 1
