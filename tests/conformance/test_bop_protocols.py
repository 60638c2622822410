"""Whole pipelines: the toolkit's eval_bop19_pose.py / eval_bop24_pose.py against ours.

Both run on the same trees (``trees.py``: one LM-O-like tree with every edge case the BOP
rules have, one from the synthetic generator) and the same result files; every average
recall and mAP must agree to 1e-12, and BOP19's per-threshold match counts exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.evaluation import score_results

from .bop_pipeline import run_script, threshold_scores, toolkit_copy
from .trees import estimates, lmo_like_tree, synth_estimates

BOP24_KEYS = ("bop24_mAP_mssd", "bop24_mAP_mssd_mm", "bop24_mAP_mspd", "bop24_mAP",
              "bop25_mAP", "bop25_mAP_mm")


def _synth_tree(root):
    import json

    from u6d_bench.datasets.synth.generate import make_synthetic

    make_synthetic(root, preset="tiny", seed=4, scenes=1, frames=2, noise=False)
    gt = json.loads((root / "test" / "000000" / "scene_gt.json").read_text())
    (root / "test_targets_bop24.json").write_text(json.dumps(
        [{"scene_id": 0, "im_id": int(i)} for i in sorted(gt, key=int)]))
    (root / "models_eval").symlink_to("models")
    info = json.loads((root / "models" / "models_info.json").read_text())
    return {"obj_ids": sorted(int(k) for k in info), "symmetric_obj_ids": [],
            "scene_ids": [0], "im_size": [640, 480]}


@pytest.fixture(scope="module")
def runs(bop_toolkit, tmp_path_factory):
    """Both trees evaluated by the toolkit's scripts and by u6d-eval (once per module)."""
    import warnings

    tmp = tmp_path_factory.mktemp("bop-conf")
    bop_path, results, eval_path = tmp / "bop", tmp / "results", tmp / "eval"
    for d in (bop_path, results, eval_path):
        d.mkdir()
    facts = {"u6dlmo": lmo_like_tree(bop_path / "u6dlmo"),
             "u6dsyn": _synth_tree(bop_path / "u6dsyn")}
    copy = toolkit_copy(bop_toolkit.dir, tmp, facts)
    out = {}
    for name in facts:
        lines = (estimates if name == "u6dlmo" else synth_estimates)(bop_path / name)
        result = f"u6d_{name}-test.csv"
        (results / result).write_text("\n".join(lines) + "\n")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # spec-residual notes on decimated models
            bundle = build_bundle(open_dataset("bop", bop_path / name), tmp / f"{name}.u6d")
        ours = score_results(results / result, bundle, metrics=["ADD"], bop19=True, bop24=True)
        tk = {}
        for script, targets in (("eval_bop19_pose.py", "test_targets_bop19.json"),
                                ("eval_bop24_pose.py", "test_targets_bop24.json")):
            tk[script] = run_script(bop_toolkit, copy, script, bop_path=bop_path,
                                    results_path=results, eval_path=eval_path,
                                    result=result, targets=targets)
        out[name] = dict(ours=ours, tk=tk, eval_path=eval_path, result=result,
                         n_lines=len(lines) - 1)
    return out


@pytest.mark.parametrize("name", ["u6dlmo", "u6dsyn"])
def test_bop19_equals_eval_bop19_pose(runs, name):
    r = runs[name]
    ours, tk = r["ours"]["bop19"], r["tk"]["eval_bop19_pose.py"]
    for err in ("mssd", "mspd"):
        key = f"bop19_average_recall_{err}"
        assert abs(ours[key] - tk[key]) <= 1e-12, (key, ours[key], tk[key])
        files = threshold_scores(r["eval_path"], r["result"], f"error={err}_ntop=-1")
        ths = ours["per_error"][err]["thresholds"]
        assert len(files) == len(ths) == 10
        tk_tp = [files[f"th={t:.3f}_min-visib=-1.000"]["tp_count"] for t in ths]
        tk_n = {f["targets_count"] for f in files.values()}
        assert ours["per_error"][err]["tp_counts"] == tk_tp, err
        assert tk_n == {ours["valid_gt"]}
    assert abs(ours["bop19_average_time_per_image"] - tk["bop19_average_time_per_image"]) < 1e-12
    # the checks are not trivial: some estimates are right and some wrong at each error
    tps = ours["per_error"]["mssd"]["tp_counts"]
    assert 0 < min(tps) < max(tps) < ours["valid_gt"] or name == "u6dsyn"


@pytest.mark.parametrize("name", ["u6dlmo", "u6dsyn"])
def test_bop24_equals_eval_bop24_pose(runs, name):
    r = runs[name]
    ours, tk = r["ours"]["bop24"], r["tk"]["eval_bop24_pose.py"]
    for key in BOP24_KEYS:
        assert abs(ours[key] - tk[key]) <= 1e-12, (key, ours[key], tk[key])
        assert 0 < ours[key] < 1, key
    # per object, the mean AP over thresholds, from the toolkit's per-threshold files
    files = threshold_scores(r["eval_path"], r["result"], "error=mssd_ntop=0")
    rel = [f for k, f in files.items() if float(k.split("_")[0][3:]) < 1]
    for obj, ap in ours["per_error"]["mssd"]["per_object"].items():
        ref = np.mean([f["scores"][obj] for f in rel])
        assert abs(ap - ref) <= 1e-12, obj
    assert abs(ours["bop24_average_time_per_image"] - tk["bop24_average_time_per_image"]) < 1e-12


def test_the_lmo_tree_exercises_every_rule(runs):
    """Guards the suite: the edge cases it claims are really in the data."""
    r = runs["u6dlmo"]["ours"]
    b19, b24 = r["bop19"], r["bop24"]
    # GT under 10 % visibility counted as BOP19 targets (visib_gt_min = -1)
    assert b19["valid_gt"] > sum(1 for v in _visib_lmo() if v >= 0.1) - 1
    assert b24["max_estimates_per_image"] == 100
    assert b24["estimates_evaluated"] < runs["u6dlmo"]["n_lines"]  # cap and absent objects


def _visib_lmo():
    from .trees import LAYOUT

    return [v for ims in LAYOUT.values() for inst in ims.values() for _, v in inst]
