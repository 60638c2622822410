"""Typed scores: Scores.from_json(evaluation.scores).to_json() gives back the same dict,
key order and number types included, so scores.json is byte-identical either way."""

import json

import numpy as np
import pytest

from tests.evaluation.test_evaluate import ALL, as_results, toy_bundle
from u6d_bench.datasets.bundle import Bundle
from u6d_bench.errors import U6DError
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.report import scores_json
from u6d_bench.evaluation.scores import BopScores, MetricScore, Scores
from u6d_bench.records import ObjectModel, ResultTable
from u6d_bench.symmetry.spec import SymmetrySpec


def assert_round_trip(doc: dict) -> Scores:
    s = Scores.from_json(doc)
    back = s.to_json()
    assert back == doc
    # order and types too: the written file is the same bytes
    assert json.dumps(back) == json.dumps(doc)
    assert scores_json(back) == scores_json(doc)
    # and through the JSON text (what a reader of scores.json has)
    text = scores_json(doc)
    assert scores_json(Scores.from_json(text).to_json()) == text
    return s


def demo_like():
    """Two objects (a cube and a continuous can), misses, extras, an image without GT."""
    b = toy_bundle(n_inst=(2, 1, 1))
    o = b.objects[3]
    can = ObjectModel(obj_id=5, name="can", points=o.points, diameter_m=o.diameter_m,
                      box_diagonal_m=o.box_diagonal_m, spec=SymmetrySpec.continuous([0, 0, 1]))
    gt = b.gt
    obj = gt.obj_id.copy()
    obj[1] = 5
    gt5 = type(gt)(scene_id=gt.scene_id, im_id=gt.im_id, obj_id=obj, R=gt.R, t_m=gt.t_m,
                   visib_fract=np.array([0.5, 0.05, 0.9, 0.3]))
    bundle = Bundle(manifest={"split": "demo-like", "source": "synthetic"},
                    objects={3: o, 5: can}, gt=gt5, images=b.images)
    rng = np.random.default_rng(0)
    rows = np.array([0, 1, 2, 2])  # GT 3 missing, GT 2 twice (one extra)
    t = gt5.t_m[rows] + rng.normal(0, 0.01, (4, 3))
    res = ResultTable(scene_id=gt5.scene_id[rows], im_id=gt5.im_id[rows],
                      obj_id=gt5.obj_id[rows], score=np.array([0.9, 0.8, 0.7, 0.2]),
                      R=gt5.R[rows], t_m=t, time_s=np.full(4, 0.25), line=np.arange(4) + 2)
    return bundle, res


@pytest.mark.parametrize("opts", [
    dict(metrics=ALL),  # the BOP modes need a bundle with BOP tables: the LM-O test below
    dict(metrics=["ADD", "ADD-S", "RE"], auc="absolute", max_threshold_m=0.05),
    dict(metrics=["ACPD", "IADD"]),
])
def test_demo_like_scores_round_trip(opts):
    bundle, res = demo_like()
    doc = evaluate(bundle, res, **opts).scores
    s = assert_round_trip(doc)
    assert s.counts.gt == 4 and s.counts.missing == 1 and s.counts.extra == 1
    assert sorted(s.objects) == [3, 5] and s.objects[5].symmetry == doc["per_object"]["5"][
        "symmetry"]
    assert s.bop19 is None
    if "ACPD" in opts["metrics"]:
        assert 5 in s.metric("ACPD").objects_excluded


def test_lmo_scores_round_trip(tmp_path, lmo_bundle):
    from u6d_bench.evaluation import evaluate_file, write_report
    from u6d_bench.results import write_results

    gt = lmo_bundle.gt
    rng = np.random.default_rng(1)
    t = gt.t_m + rng.normal(0, 0.003, gt.t_m.shape)
    write_results(tmp_path / "r.csv", as_results(gt, t=t))
    ev = evaluate_file(tmp_path / "r.csv", lmo_bundle, metrics=ALL, bop19=True, bop24=True)
    s = assert_round_trip(ev.scores)
    # the file u6d-eval writes is the typed scores' JSON, byte for byte
    path = write_report(ev, tmp_path / "report", plots=False)["scores"]
    assert scores_json(Scores.read(path).to_json()) == path.read_text()
    assert s.provenance.bundle_sha256 == lmo_bundle.sha256
    assert s.provenance.split == "lmo-test"
    assert isinstance(s.bop19, BopScores) and s.bop19.protocol == "bop19"
    assert s.bop19.figures["bop19_average_recall_mssd"] == ev.scores["bop19"][
        "bop19_average_recall_mssd"]
    assert s.bop24.figures["bop24_mAP"] == ev.scores["bop24"]["bop24_mAP"]


def test_queries_match_the_dict():
    bundle, res = demo_like()
    doc = evaluate(bundle, res, metrics=["ADD", "ADD-S", "RE"]).scores
    s = Scores.from_json(doc)
    assert s.auc("ADD-S") == doc["metrics"]["ADD-S"]["auc_pooled"]
    assert s.auc("add_s") == s.auc("adds") == s.auc("ADD-S")
    assert s.auc("ADD", mean_per_object=True) == doc["metrics"]["ADD"]["auc_mean_per_object"]
    assert isinstance(s.metric("ADD"), MetricScore)
    po = s.per_object("ADD-S")
    assert list(po.index) == [3, 5]
    assert po.loc[5, "auc"] == doc["metrics"]["ADD-S"]["per_object"]["5"]["auc"]
    frame = s.to_frame()
    assert list(frame.index) == [3, 5] and "RE AUC" not in frame.columns
    assert frame.loc[3, "ADD AUC"] == doc["metrics"]["ADD"]["per_object"]["3"]["auc"]
    assert frame.loc[3, "matched"] == doc["per_object"]["3"]["matched"]
    assert s.summary() == {"ADD": s.auc("ADD"), "ADD-S": s.auc("ADD-S")}
    with pytest.raises(U6DError, match="RE has no AUC"):
        s.auc("RE")
    with pytest.raises(U6DError, match="'IADD' was not evaluated.*ADD, ADD-S, RE"):
        s.auc("IADD")


def test_unknown_keys_are_kept_and_missing_ones_refused():
    bundle, res = demo_like()
    doc = evaluate(bundle, res, metrics=["ADD"]).scores
    doc = json.loads(json.dumps(doc))
    doc["from_the_future"] = {"x": 1}
    doc["counts"]["new_count"] = 7
    doc["metrics"]["ADD"]["new_field"] = "y"
    s = assert_round_trip(doc)
    assert s.other["from_the_future"] == {"x": 1} and s.counts.other == {"new_count": 7}
    del doc["counts"]["matched"]
    with pytest.raises(U6DError, match="counts lacks matched"):
        Scores.from_json(doc)
    with pytest.raises(U6DError, match="not JSON"):
        Scores.from_json("{oops")
