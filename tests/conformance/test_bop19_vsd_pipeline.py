"""The whole BOP19 evaluation with VSD against the toolkit's own eval_bop19_pose.py
(vispy on headless Mesa), on a synthetic tree with depth and perturbed-GT estimates.

Every other estimate's rotation is scaled by 1.02 (the file's matrices are rendered, as
the toolkit renders them). AR_MSSD, AR_MSPD and the time per image are equal to 1e-12.
Every pair's VSD errors equal the toolkit's (its error files) within ERR_TOL: the
pixels the two renderers decide differently (docs/evaluation.md). AR_VSD can then differ
only through (pair, tau, theta) whose error lies that close to theta, each moving one
recall by 1 / valid GT:
``|dAR_VSD| <= n_close / (100 n_valid)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.depth_store import open_depth
from u6d_bench.datasets.synth import make_synthetic
from u6d_bench.evaluation.bop import localization, tables_of
from u6d_bench.evaluation.evaluate import evaluate
from u6d_bench.evaluation.vsd_inputs import vsd_errors
from u6d_bench.metrics.vsd import BOP19_THETAS
from u6d_bench.results import read_results

from .bop_scripts import (
    patched_toolkit,
    perturbed_results,
    run_bop_script,
    toolkit_vsd_errors,
)

#: |VSD error(ours) - VSD error(toolkit)| allowed per pair and tau (a few edge pixels of
#: thousands; observed <= 3e-4).
ERR_TOL = 2e-3
#: Every other estimate's rotation is scaled by this: VSD must render the file's matrices
#: as the toolkit does (issue 24: with projected rotations AR_VSD read 0.7100 against
#: the toolkit's 0.7007, and per-pair errors differed by up to 0.249).
SCALE = 1.02


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("u6dsyn") / "u6dsyn"
    make_synthetic(root, preset="tiny", scenes=1, frames=2, seed=3)
    return root


def test_bop19_with_vsd_equals_eval_bop19_pose(bop_toolkit, tree, tmp_path):
    csv = tmp_path / "mine_u6dsyn-test.csv"
    n = perturbed_results(tree, csv, per_gt=2, seed=1)
    assert n > 10
    _scale_rotations(csv, SCALE)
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
    # Per pair: our VSD errors against the toolkit's error files.
    tables = tables_of(bundle)
    res = read_results(csv, bundle=bundle)
    loc = localization(tables, res)
    tk_err = toolkit_vsd_errors(tmp_path / "tk" / "eval", csv.stem)
    p, gt = loc.pairs, tables.gt
    assert res.R_raw is not None
    assert np.abs(np.linalg.det(res.R_raw[1::2]) - SCALE ** 3).max() < 1e-6  # as written
    errs = vsd_errors(
        res.R_raw[p.pair_est], res.t_m[p.pair_est], gt["R"][p.pair_gt],
        gt["t_mm"][p.pair_gt] / 1000.0, gt["obj_id"][p.pair_gt], p.pair_gt,
        _image_rows(tables, p.pair_gt), tables.images["scene_id"], tables.images["im_id"],
        tables.images["K"], np.array([tables.models_info[int(o)]["diameter"] / 1000.0
                                      for o in gt["obj_id"][p.pair_gt]]),
        open_depth(bundle), delta_m=0.015)
    assert len(tk_err) == len(p.pair_est) > 10
    for k, (e, g) in enumerate(zip(p.pair_est, p.pair_gt)):
        same = np.flatnonzero((res.scene_id == res.scene_id[e]) & (res.im_id == res.im_id[e])
                              & (res.obj_id == res.obj_id[e]))
        key = (int(gt["scene_id"][g]), int(gt["im_id"][g]), int(gt["obj_id"][g]),
               int(np.flatnonzero(same == e)[0]), int(gt["gt_id"][g]))
        assert np.abs(errs[k] - np.array(tk_err[key])).max() <= ERR_TOL, (key, errs[k])
    n_close = int((np.abs(errs[..., None] - np.array(BOP19_THETAS)) <= ERR_TOL).sum())
    bound = n_close / (100.0 * loc.n_targets) + 1e-12
    d_vsd = abs(ours["bop19_average_recall_vsd"] - theirs["bop19_average_recall_vsd"])
    assert d_vsd <= bound, (d_vsd, n_close)
    assert abs(ours["bop19_average_recall"] - theirs["bop19_average_recall"]) <= bound / 3
    assert 0.05 < theirs["bop19_average_recall_vsd"] < 0.95  # not a trivial case


def _scale_rotations(csv, scale):
    """Every other row's R times ``scale`` (rotations badly off orthonormal, as a file
    with a units slip in R or a non-normalised quaternion conversion has them)."""
    lines = csv.read_text().splitlines()
    for k in range(2, len(lines), 2):  # file lines 3, 5, ...: result rows 1, 3, ...
        f = lines[k].split(",")
        f[4] = " ".join(repr(float(x) * scale) for x in f[4].split())
        lines[k] = ",".join(f)
    csv.write_text("\n".join(lines) + "\n")


def _image_rows(tables, gt_rows):
    ims = tables.images
    code = {(int(a), int(b)): i for i, (a, b) in
            enumerate(zip(ims["scene_id"].tolist(), ims["im_id"].tolist()))}
    return np.array([code[(int(tables.gt["scene_id"][g]), int(tables.gt["im_id"][g]))]
                     for g in gt_rows], dtype=np.int64)
