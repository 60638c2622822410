"""Scoring correctness on the real LM-O scene and on small hand-made bundles."""

import math

import numpy as np
import pytest

from u6d_bench.datasets.bundle import Bundle
from u6d_bench.evaluation import evaluate, score_results
from u6d_bench.geometry.transforms import rotation_about_axis
from u6d_bench.records import GTTable, ImageTable, ObjectModel, ResultTable
from u6d_bench.results import write_results

ALL = ["ADD", "ADD-S", "IADD", "ACPD", "MCPD", "MSSD", "MSPD", "RE", "TE"]


def as_results(gt, R=None, t=None, score=None, rows=None):
    rows = np.arange(len(gt)) if rows is None else rows
    n = len(rows)
    return ResultTable(
        scene_id=gt.scene_id[rows], im_id=gt.im_id[rows], obj_id=gt.obj_id[rows],
        score=np.ones(n) if score is None else score,
        R=(gt.R[rows] if R is None else R).copy(), t_m=(gt.t_m[rows] if t is None else t).copy(),
        time_s=np.full(n, 0.1), line=np.arange(n) + 2,
    )


def proper(R):
    from u6d_bench.geometry.transforms import orthonormalize

    return orthonormalize(R)


def test_perfect_results_score_100_on_every_metric(tmp_path, lmo_bundle):
    write_results(tmp_path / "gt.csv", as_results(lmo_bundle.gt))
    s = score_results(tmp_path / "gt.csv", lmo_bundle, metrics=ALL, bop19=True)
    for name, e in s["metrics"].items():
        if e["auc_pooled"] is not None:
            assert e["auc_pooled"] == pytest.approx(100, abs=1e-6), name
            assert e["auc_mean_per_object"] == pytest.approx(100, abs=1e-6), name
        assert e["median_error"] == pytest.approx(0, abs=1e-6), name
    b19 = s["bop19"]
    assert b19["bop19_average_recall_mssd"] == 1.0 and b19["bop19_average_recall_mspd"] == 1.0
    assert b19["valid_gt"] == len(lmo_bundle.gt)
    c = s["counts"]
    assert c["gt"] == c["matched"] == len(lmo_bundle.gt) and c["missing"] == c["extra"] == 0
    assert s["bundle"]["sha256"] == lmo_bundle.sha256 and s["results"]["sha256"]
    assert s["per_object"]["11"]["name"] == "glue"
    assert s["metrics"]["ADD"]["per_object"]["1"]["name"] == "ape"


def test_gt_under_a_symmetry_scores_100_on_iadd_and_acpd_not_add(lmo_bundle):
    gt = lmo_bundle.gt
    spec = lmo_bundle.objects[11].spec
    R_S, t_S = spec.R[1], spec.t[1]
    R, t = proper(gt.R), gt.t_m.copy()
    glue = gt.obj_id == 11
    t[glue] = np.einsum("nij,j->ni", R[glue], t_S) + t[glue]
    R[glue] = R[glue] @ R_S
    ev = evaluate(lmo_bundle, as_results(gt, R, t), metrics=["ADD", "IADD", "ACPD", "ADD-S"])
    m = ev.scores["metrics"]
    for name in ("IADD", "ACPD"):
        assert m[name]["auc_pooled"] == pytest.approx(100, abs=1e-6)
    assert m["ADD"]["per_object"]["11"]["auc"] < 80
    assert m["ADD"]["per_object"]["1"]["auc"] == pytest.approx(100)
    assert m["ADD-S"]["per_object"]["11"]["auc"] > 95  # symmetry-agnostic, small residual


def test_empty_file_scores_zero_and_reports_every_gt_missing(tmp_path, lmo_bundle):
    (tmp_path / "empty.csv").write_text("")
    s = score_results(tmp_path / "empty.csv", lmo_bundle, bop19=True)
    assert s["counts"]["missing"] == len(lmo_bundle.gt) and s["counts"]["matched"] == 0
    for e in s["metrics"].values():
        assert e["auc_pooled"] == 0 and e["auc_mean_per_object"] == 0
    assert s["bop19"]["bop19_average_recall_mssd"] == 0


def test_shuffling_rows_changes_nothing(tmp_path, lmo_bundle):
    gt = lmo_bundle.gt
    rng = np.random.default_rng(0)
    rows = np.concatenate([np.arange(len(gt)), rng.integers(0, len(gt), 150)])
    t = gt.t_m[rows] + rng.normal(scale=0.01, size=(len(rows), 3))
    score = rng.choice([0.2, 0.5, 0.8], size=len(rows))  # many ties
    res = as_results(gt, proper(gt.R[rows]), t, score, rows)
    write_results(tmp_path / "a.csv", res)
    perm = rng.permutation(len(rows))
    write_results(tmp_path / "b.csv", as_results(gt, res.R[perm], res.t_m[perm],
                                                  score[perm], rows[perm]))
    a = score_results(tmp_path / "a.csv", lmo_bundle)
    b = score_results(tmp_path / "b.csv", lmo_bundle)
    assert a["metrics"] == b["metrics"] and a["counts"] == b["counts"]
    assert a["counts"]["extra"] == 150


def test_hand_computed_errors_on_lmo(lmo_bundle):
    gt = lmo_bundle.gt
    R, t = proper(gt.R), gt.t_m.copy()
    ape, glue = gt.obj_id == 1, gt.obj_id == 11
    theta = math.radians(10.0)
    Rz = rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.array(theta))
    R_e, t_e = R.copy(), t.copy()
    R_e[ape] = R[ape] @ Rz  # 10 degrees about the model's own z axis
    d = np.array([0.005, 0.0, 0.0])
    t_e[glue] = t[glue] + d  # 5 mm in the camera frame
    ev = evaluate(lmo_bundle, as_results(gt, R_e, t_e), metrics=["ADD", "IADD", "ACPD", "RE", "TE"])
    err = ev.errors
    pa = lmo_bundle.objects[1].points
    add_ape = np.mean(2 * math.sin(theta / 2) * np.hypot(pa[:, 0], pa[:, 1]))
    np.testing.assert_allclose(err.loc[ape, "add_m"], add_ape, rtol=1e-9)
    np.testing.assert_allclose(err.loc[ape, "iadd_m"], add_ape, rtol=1e-9)
    np.testing.assert_allclose(err.loc[ape, "re_deg"], 10.0, rtol=1e-9)
    np.testing.assert_allclose(err.loc[ape, "te_m"], 0.0, atol=1e-12)
    np.testing.assert_allclose(err.loc[glue, "add_m"], 0.005, rtol=1e-9)
    np.testing.assert_allclose(err.loc[glue, "add_mm"], 5.0, rtol=1e-9)
    # ACPD of glue: min over {identity, the flip} of the mean distance, by hand.
    spec = lmo_bundle.objects[11].spec
    pg = lmo_bundle.objects[11].points
    i = np.flatnonzero(glue)[0]
    est = pg @ R_e[i].T + t_e[i]
    alts = [pg @ (R[i] @ Rs).T + (R[i] @ ts + t[i]) for Rs, ts in zip(spec.R, spec.t)]
    want = min(np.linalg.norm(est - a, axis=1).mean() for a in alts)
    assert err.loc[i, "acpd_m"] == pytest.approx(want, rel=1e-9)
    # The relative AUC of a constant error is 100 (1 - e / thr), by hand.
    thr_ape = 0.5 * lmo_bundle.objects[1].box_diagonal_m
    thr_glue = 0.5 * lmo_bundle.objects[11].box_diagonal_m
    auc = ev.scores["metrics"]["ADD"]
    exp_ape = 100 * np.mean(np.clip(1 - err.loc[ape, "add_m"] / thr_ape, 0, 1))
    assert auc["per_object"]["1"]["auc"] == pytest.approx(exp_ape)
    assert auc["per_object"]["11"]["auc"] == pytest.approx(100 * (1 - 0.005 / thr_glue))
    n1, n11 = ape.sum(), glue.sum()
    pooled = (exp_ape * n1 + 100 * (1 - 0.005 / thr_glue) * n11) / (n1 + n11)
    assert auc["auc_pooled"] == pytest.approx(pooled)
    # Absolute (the toolbox's VOCap, 0.1 m): n equal 5 mm errors give the right-endpoint
    # sum 0.005 x (1/n) + 0.095 x 1, over 0.1.
    ab = evaluate(lmo_bundle, as_results(gt, R, t_e), metrics=["ADD"], auc="absolute")
    want = 100 * (0.005 / n11 + 0.095) / 0.1
    assert ab.scores["metrics"]["ADD"]["per_object"]["11"]["auc"] == pytest.approx(want)


def test_errors_table_names_lines_and_units(tmp_path, lmo_bundle):
    gt = lmo_bundle.gt
    rows = np.arange(len(gt))[::-1]  # file order differs from GT order
    write_results(tmp_path / "r.csv", as_results(gt, rows=rows))
    from u6d_bench.evaluation import evaluate_file

    ev = evaluate_file(tmp_path / "r.csv", lmo_bundle, metrics=["ADD", "MSPD", "RE"])
    e = ev.errors
    np.testing.assert_array_equal(e["add_line"].to_numpy()[rows], np.arange(len(gt)) + 2)
    assert {"add_m", "add_mm", "mspd_px", "re_deg", "obj_name"} <= set(e.columns)
    assert set(e["obj_name"]) == {"ape", "glue"}


def toy_bundle(visib=(np.nan,) * 4, n_inst=(1, 1, 1, 1)):
    """One cube object, one image per entry of n_inst with that many instances."""
    g = np.linspace(-0.05, 0.05, 5)
    pts = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T
    obj = ObjectModel(obj_id=3, name="cube", points=pts, diameter_m=float(np.sqrt(3) * 0.1),
                      box_diagonal_m=float(np.sqrt(3) * 0.1))
    im = np.repeat(np.arange(len(n_inst)), n_inst)
    G = len(im)
    t = np.stack([np.arange(G) * 0.3, np.zeros(G), np.full(G, 1.0)], 1)
    gt = GTTable(scene_id=np.zeros(G, np.int64), im_id=im, obj_id=np.full(G, 3),
                 R=np.repeat(np.eye(3)[None], G, 0), t_m=t,
                 visib_fract=np.resize(np.asarray(visib, float), G))
    I = len(n_inst)
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    images = ImageTable(scene_id=np.zeros(I, np.int64), im_id=np.arange(I),
                        K=np.repeat(K[None], I, 0), width=np.full(I, 640), height=np.full(I, 480))
    return Bundle(manifest={"split": "toy"}, objects={3: obj}, gt=gt, images=images)


def test_multi_instance_greedy_matching_and_extras():
    b = toy_bundle(n_inst=(3,))
    gt = b.gt
    # Three estimates for the image: the best-scored sits on instance 1, the second
    # between 0 and 1 (closer to 0), the third is beyond the top-n? no: n = 3, add a 4th.
    t = np.array([gt.t_m[1], gt.t_m[0] + [0.1, 0, 0], gt.t_m[2] + [0.01, 0, 0],
                  gt.t_m[2]])
    res = ResultTable(scene_id=np.zeros(4, np.int64), im_id=np.zeros(4, np.int64),
                      obj_id=np.full(4, 3), score=np.array([0.9, 0.8, 0.7, 0.1]),
                      R=np.repeat(np.eye(3)[None], 4, 0), t_m=t, time_s=np.full(4, 0.1),
                      line=np.arange(4) + 2)
    ev = evaluate(b, res, metrics=["ADD"])
    e = ev.errors
    np.testing.assert_allclose(e["add_m"], [0.1, 0.0, 0.01])
    np.testing.assert_array_equal(e["add_line"], [3, 2, 4])
    assert ev.scores["counts"]["extra"] == 1 and ev.scores["counts"]["matched"] == 3


def with_bop_tables(b, targets19=None):
    """The toy bundle with raw BOP tables made from its own GT (mm)."""
    from dataclasses import replace

    from u6d_bench.datasets.bop_tables import make_tables

    gt = b.gt
    gid = np.zeros(len(gt), np.int64)
    for k in range(1, len(gt)):
        gid[k] = gid[k - 1] + 1 if gt.im_id[k] == gt.im_id[k - 1] else 0
    cols = {"scene_id": gt.scene_id, "im_id": gt.im_id, "obj_id": gt.obj_id, "gt_id": gid,
            "R": gt.R, "t_mm": gt.t_m * 1000.0, "visib_fract": gt.visib_fract}
    ims = {"scene_id": b.images.scene_id, "im_id": b.images.im_id, "K": b.images.K,
           "width": b.images.width}
    o = b.objects[3]
    t = make_tables("toy", cols, ims, {3: {"diameter": o.diameter_m * 1000.0}},
                    {3: o.points * 1000.0}, targets19=targets19)
    return replace(b, bop=t)


def test_bop19_keeps_gt_under_10_percent_and_uses_thresholds():
    b = with_bop_tables(toy_bundle(visib=(0.05, 0.5, 0.9, 0.3)))
    gt = b.gt
    diam = b.objects[3].diameter_m
    t = gt.t_m.copy()
    t[2] += [0.22 * diam, 0, 0]  # MSSD = 0.22 x diameter: correct from threshold 0.25 on
    rows = np.array([1, 2, 3])  # no estimate for the 5 %-visible instance: a miss
    res = ResultTable(scene_id=gt.scene_id[rows], im_id=gt.im_id[rows], obj_id=gt.obj_id[rows],
                      score=np.ones(3), R=gt.R[rows], t_m=t[rows], time_s=np.full(3, 0.1),
                      line=np.arange(3) + 2)
    s = evaluate(b, res, metrics=["ADD"], bop19=True).scores["bop19"]
    assert s["valid_gt"] == 4  # visib_gt_min = -1: the 5 % instance is a target too
    assert s["per_error"]["mssd"]["tp_counts"] == [2] * 4 + [3] * 6
    assert s["bop19_average_recall_mssd"] == np.mean([0.5] * 4 + [0.75] * 6)


def test_bop19_valid_gt_are_the_inst_count_most_visible():
    b = toy_bundle(visib=(0.05, 0.5, 0.02), n_inst=(3,))
    t19 = {"scene_id": np.zeros(1, np.int64), "im_id": np.zeros(1, np.int64),
           "obj_id": np.full(1, 3), "inst_count": np.full(1, 2)}
    b = with_bop_tables(b, targets19=t19)
    gt = b.gt
    # three estimates, one on each instance; only the two best scores are kept (n_top = 2)
    res = ResultTable(scene_id=gt.scene_id, im_id=gt.im_id, obj_id=gt.obj_id,
                      score=np.array([0.5, 0.9, 0.7]), R=gt.R, t_m=gt.t_m,
                      time_s=np.full(3, 0.1), line=np.arange(3) + 2)
    s = evaluate(b, res, metrics=["ADD"], bop19=True).scores["bop19"]
    # valid: instances 1 (0.5) and 0 (0.05); kept: the estimates on 1 and 2 (0.9, 0.7)
    assert s["valid_gt"] == 2 and s["per_error"]["mssd"]["tp_counts"] == [1] * 10


def test_bop_modes_refuse_a_bundle_without_bop_tables(lmo_bundle):
    from u6d_bench.errors import U6DError

    b = toy_bundle()
    res = as_results(b.gt)
    with pytest.raises(U6DError, match="raw BOP tables") as e:
        evaluate(b, res, metrics=["ADD"], bop19=True)
    assert "u6d-bench build" in (e.value.hint or "")


def test_acpd_skips_continuous_objects_with_a_reason():
    from u6d_bench.symmetry.spec import SymmetrySpec

    b = toy_bundle()
    o = b.objects[3]
    cyl = ObjectModel(obj_id=3, name="can", points=o.points, diameter_m=o.diameter_m,
                      box_diagonal_m=o.box_diagonal_m, spec=SymmetrySpec.continuous([0, 0, 1]))
    b2 = Bundle(manifest=b.manifest, objects={3: cyl}, gt=b.gt, images=b.images)
    res = ResultTable(scene_id=b.gt.scene_id, im_id=b.gt.im_id, obj_id=b.gt.obj_id,
                      score=np.ones(4), R=b.gt.R, t_m=b.gt.t_m, time_s=np.full(4, 0.1),
                      line=np.arange(4) + 2)
    s = evaluate(b2, res, metrics=["ACPD", "IADD"]).scores["metrics"]
    assert "3" in s["ACPD"]["objects_excluded"] and s["ACPD"]["gt_evaluated"] == 0
    assert s["IADD"]["auc_pooled"] == pytest.approx(100)


def test_bop_modes_use_the_files_matrices_not_the_repaired_ones():
    from dataclasses import replace

    from u6d_bench.evaluation.bop import localization, pair_errors
    from u6d_bench.metrics.bop_errors import mssd_set

    b = with_bop_tables(toy_bundle(visib=(0.5, 0.5, 0.5, 0.5)))
    gt = b.gt
    res = as_results(gt)
    R_raw = gt.R + np.random.default_rng(0).normal(scale=2e-3, size=gt.R.shape)
    res = replace(res, R_raw=R_raw, t_mm=gt.t_m * 1000.0 + 0.25)
    loc = localization(b.bop, res)
    got = pair_errors(b.bop, res, loc.pairs, "mssd")
    e, g = loc.pairs.pair_est, loc.pairs.pair_gt
    want = mssd_set(R_raw[e], res.t_mm[e], b.bop.gt["R"][g], b.bop.gt["t_mm"][g],
                    b.bop.vertices[3], np.eye(3)[None], np.zeros((1, 3)))
    np.testing.assert_array_equal(got, want)
    assert not np.allclose(got, pair_errors(b.bop, as_results(gt), loc.pairs, "mssd"))
