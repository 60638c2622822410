"""The whole BOP19 evaluation with VSD against the toolkit's own eval_bop19_pose.py
(vispy on headless Mesa), on a synthetic tree with depth and perturbed-GT estimates.

AR_MSSD, AR_MSPD and the time per image are equal to 1e-12; AR_VSD (and so the overall
AR) within the renderer tolerance of docs/evaluation.md: a VSD error can move by the
pixels the two renderers decide differently, which changes a recall only where an error
lies that close to a threshold theta; on this tree the ARs come out equal.
"""

from __future__ import annotations

import pytest

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.synth import make_synthetic
from u6d_bench.evaluation.evaluate import evaluate
from u6d_bench.results import read_results

from .bop_scripts import patched_toolkit, perturbed_results, run_bop_script

#: |AR_VSD(ours) - AR_VSD(toolkit)| allowed (see the module docstring).
AR_VSD_TOL = 0.01


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("u6dsyn") / "u6dsyn"
    make_synthetic(root, preset="tiny", scenes=1, frames=2, seed=3)
    return root


def test_bop19_with_vsd_equals_eval_bop19_pose(bop_toolkit, tree, tmp_path):
    csv = tmp_path / "mine_u6dsyn-test.csv"
    n = perturbed_results(tree, csv, per_gt=2, seed=1)
    assert n > 10
    bundle = build_bundle(open_dataset("synthetic", tree), tmp_path / "b.u6d")
    assert "vsd/index.json" in bundle.manifest["members"]
    ours = evaluate(bundle, read_results(csv, bundle=bundle), bop19=True, vsd=True,
                    metrics=["ADD"]).scores["bop19"]
    toolkit = patched_toolkit(bop_toolkit.dir, tmp_path / "tk", "u6dsyn", tree)
    run = run_bop_script(bop_toolkit.python, toolkit, tmp_path / "tk", "eval_bop19_pose.py",
                         csv, timeout=3000)
    theirs = run.scores
    for k in ("bop19_average_recall_mssd", "bop19_average_recall_mspd",
              "bop19_average_time_per_image"):
        assert abs(ours[k] - theirs[k]) <= 1e-12, k
    assert abs(ours["bop19_average_recall_vsd"] - theirs["bop19_average_recall_vsd"]) \
        <= AR_VSD_TOL
    assert abs(ours["bop19_average_recall"] - theirs["bop19_average_recall"]) <= AR_VSD_TOL / 3
    assert 0.05 < theirs["bop19_average_recall_vsd"] < 0.95  # not a trivial case
