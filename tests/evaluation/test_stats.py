"""Recall at 0.1 d, ADD(-S), error statistics and per-object AR against brute force."""

import dataclasses

import numpy as np
import pytest

from tests.evaluation.lmo import gt_results
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.stats import error_statistics, per_object_ar, recall_curve


def test_error_statistics_brute_force():
    e = np.array([0.001, 0.003, 0.004, 0.008, 0.02, np.inf, np.nan])  # metres
    s = error_statistics(e, "m")
    fin = np.array([1, 3, 4, 8, 20.0])
    assert s["unit"] == "mm" and s["matched"] == 5 and s["evaluated"] == 6
    assert s["mean"] == pytest.approx(fin.mean())
    assert (s["q1"], s["median"], s["q3"]) == pytest.approx(tuple(np.percentile(fin, [25, 50, 75])))
    # shares over every evaluated instance (the missing one is not under anything)
    assert s["share_under"] == pytest.approx({"2": 100 / 6, "5": 300 / 6, "10": 400 / 6})
    px = error_statistics(np.array([1.0, 6.0]), "px")
    assert px["unit"] == "px" and px["share_under"]["5"] == 50
    none = error_statistics(np.array([np.inf]), "m")
    assert none["median"] is None and none["share_under"]["10"] == 0


def test_recall_and_add_or_add_s_follow_the_linemod_rule(lmo_bundle):
    rng = np.random.default_rng(1)
    r = gt_results(lmo_bundle)
    r = dataclasses.replace(r, t_m=r.t_m + rng.normal(size=r.t_m.shape) * 0.008)
    ev = evaluate(lmo_bundle, r, metrics=["ADD", "ADD-S", "RE"])
    s, err = ev.scores, ev.errors
    diam = np.array([s["per_object"][str(o)]["diameter_m"] for o in err["obj_id"]])
    add, adds = err["add_m"].to_numpy(), err["add_s_m"].to_numpy()
    assert s["metrics"]["ADD"]["recall_0.1d"] == pytest.approx(100 * np.mean(add < 0.1 * diam))
    glue = err["obj_id"].to_numpy() == 11  # C2: symmetric, so ADD-S
    assert s["per_object"]["11"]["symmetry"] != "C1" and s["per_object"]["1"]["symmetry"] == "C1"
    want = np.where(glue, adds, add) < 0.1 * diam
    assert s["add_or_add_s"]["recall_0.1d"] == pytest.approx(100 * want.mean())
    assert s["add_or_add_s"]["symmetric_objects"] == [11]
    assert s["add_or_add_s"]["per_object"]["11"] == pytest.approx(100 * want[glue].mean())
    assert s["metrics"]["ADD"]["per_object"]["1"]["recall_0.1d"] == pytest.approx(
        100 * np.mean((add < 0.1 * diam)[~glue]))
    assert "recall_0.1d" not in s["metrics"]["RE"]
    assert s["metrics"]["RE"]["error_stats"]["unit"] == "deg"
    only_add = evaluate(lmo_bundle, r, metrics=["ADD"]).scores["add_or_add_s"]
    assert only_add["recall_0.1d"] is None and "ADD-S" in only_add["note"]


def test_per_object_ar_is_the_mean_of_per_threshold_recalls(lmo_bundle):
    r = gt_results(lmo_bundle)
    rng = np.random.default_rng(2)
    r = dataclasses.replace(r, t_m=r.t_m + rng.normal(size=r.t_m.shape) * 0.01)
    b = evaluate(lmo_bundle, r, metrics=["ADD"], bop19=True).scores["bop19"]
    per = b["per_error"]["mssd"]["per_object"]
    n = {o: int((lmo_bundle.gt.obj_id == o).sum()) for o in (1, 11)}
    pooled = sum(per[str(o)] * n[o] for o in n) / sum(n.values())
    # every GT instance is a target here: the pooled AR is the count-weighted mean
    assert pooled == pytest.approx(b["bop19_average_recall_mssd"])
    assert set(per) == {"1", "11"} and all(0.0 <= v <= 1.0 for v in per.values())
    hits = np.array([1.0, 0.5, 0.0, 1.0])
    got = per_object_ar(hits, np.array([True, True, True, False]), np.array([1, 1, 2, 2]))
    assert got == {"1": 75.0, "2": 0.0}


def test_recall_curve_counts_strictly_below():
    e = np.array([0.1, 0.2, np.inf, np.nan])
    d = np.ones(4)
    assert recall_curve(e, d, np.array([0.1, 0.15, 0.3])).tolist() == pytest.approx(
        [0.0, 100 / 3, 200 / 3])
