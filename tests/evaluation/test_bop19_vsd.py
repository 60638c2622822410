"""AR_VSD inside --bop19: perfect and hopeless estimates, the pair table against the
metric called directly, the report's recall plot, and --no-vsd."""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.datasets.depth_store import open_depth
from u6d_bench.evaluation.evaluate import evaluate
from u6d_bench.evaluation.report import write_report
from u6d_bench.evaluation.vsd_inputs import vsd_pair_errors
from u6d_bench.metrics.vsd import vsd
from u6d_bench.records import ResultTable

#: A noise-free synthetic scene with depth; 100 points per object (tests/conftest.py).
DATASET_TREE = "synth-vsd"


@pytest.fixture(scope="module")
def bundle(dataset_bundle):
    return dataset_bundle


def _results(b, shift_m=0.0, t=None):
    n = len(b.gt)
    t = b.gt.t_m + np.array([shift_m, 0.0, 0.0]) if t is None else t
    return ResultTable(scene_id=b.gt.scene_id, im_id=b.gt.im_id, obj_id=b.gt.obj_id,
                       score=np.linspace(1, 0.5, n), R=b.gt.R, t_m=t, time_s=np.full(n, 0.1),
                       line=np.arange(2, n + 2))


def test_perfect_estimates_recall_everything_and_misses_nothing(bundle):
    good = evaluate(bundle, _results(bundle), bop19=True, vsd=True, metrics=["ADD"])
    assert good.scores["bop19"]["bop19_average_recall_vsd"] == 1.0
    bad = evaluate(bundle, _results(bundle, 5.0), bop19=True, vsd=True, metrics=["ADD"])
    assert bad.scores["bop19"]["bop19_average_recall_vsd"] == 0.0
    per = good.scores["bop19"]["per_error"]["vsd"]
    assert len(per["recalls"]) == 100 and per["delta_m"] == 0.015


def test_pair_errors_equal_the_metric(bundle):
    rng = np.random.default_rng(0)
    res = _results(bundle, t=bundle.gt.t_m + rng.normal(0, 0.01, bundle.gt.t_m.shape))
    src = open_depth(bundle)
    pairs = np.arange(len(bundle.gt))
    errs = vsd_pair_errors(bundle, res, pairs, pairs, src, fast=False)
    assert errs.shape == (len(pairs), 10)
    for p in pairs[:6]:
        g = int(p)
        k = np.flatnonzero((bundle.images.scene_id == bundle.gt.scene_id[g])
                           & (bundle.images.im_id == bundle.gt.im_id[g]))[0]
        V, F = src.mesh(int(bundle.gt.obj_id[g]))
        ref = vsd(res.R[g], res.t_m[g], bundle.gt.R[g], bundle.gt.t_m[g],
                  src.depth_m(int(bundle.gt.scene_id[g]), int(bundle.gt.im_id[g])),
                  bundle.images.K[k], V, F,
                  diameter_m=bundle.objects[int(bundle.gt.obj_id[g])].diameter_m, fast=False)
        assert np.abs(errs[p] - ref).max() < 1e-12
    assert 0 < errs.mean() < 1


def test_report_plots_bop19_recalls_and_no_vsd_skips(bundle, tmp_path):
    ev = evaluate(bundle, _results(bundle, 0.004), bop19=True, vsd=True, metrics=["ADD"])
    paths = write_report(ev, tmp_path / "out")
    assert paths["bop19_recalls"].stat().st_size > 1000
    skipped = evaluate(bundle, _results(bundle), bop19=True, vsd=False, metrics=["ADD"])
    b19 = skipped.scores["bop19"]
    assert "bop19_average_recall_vsd" not in b19 and b19["bop19_average_recall"] is None


@pytest.mark.parametrize("unit", ["image", "sn"])
def test_the_overall_ar_gets_an_interval(bundle, unit):
    """BOP19's AR (the mean of AR_VSD, AR_MSSD, AR_MSPD) is resampled as the mean of the
    three over the same resamples, and has an interval in the headline table."""
    from u6d_bench.evaluation.bootstrap import attach_intervals, resolve_block_lengths
    from u6d_bench.evaluation.resampling import resample_images
    from u6d_bench.evaluation.tables import headline_rows

    ev = evaluate(bundle, _results(bundle, 0.004), bop19=True, vsd=True, metrics=["ADD"])
    gt = bundle.gt
    kind = "sn" if unit == "sn" else "image"
    res = resolve_block_lengths(resample_images(gt.scene_id, gt.im_id, 60, 1, unit=kind), ev)
    reps = attach_intervals(ev, res)
    ar = ev.scores["confidence_intervals"]["intervals"]["bop19"]["AR"]
    assert ar["estimate"] == pytest.approx(100 * ev.scores["bop19"]["bop19_average_recall"])
    three = [reps.reps[("bop19", f"AR_{e}")] for e in ("VSD", "MSSD", "MSPD")]
    np.testing.assert_allclose(reps.reps[("bop19", "AR")], np.mean(three, axis=0),
                               rtol=1e-5)  # the resamples' float32 products
    assert ar["low"] <= ar["estimate"] <= ar["high"]
    _, rows = headline_rows({"x": ev.scores})
    cell = dict(rows)["AR (BOP19)"][0]
    assert (cell.low, cell.high) == (ar["low"], ar["high"])
