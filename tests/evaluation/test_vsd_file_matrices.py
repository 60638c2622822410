"""BOP19's VSD renders each estimate with the file's matrices, as the toolkit does (issue 24).

A synthetic tree whose GT rotations are off orthonormal by ~3e-3 (as LM-O's are), and a
result file that copies every GT pose as written: the toolkit renders the estimate and
the GT with the same matrices, so every VSD error is 0 at every tau. Rendering the
estimate's nearest rotation instead (what the BOP modes did before) gives errors up to
~0.02 on the same file: the contrast shows the test can fail. The toolkit's own figures on
rotations scaled by 1.02: tests/conformance/test_bop19_vsd_pipeline.py.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

import u6d_bench.evaluation.bop as bop
from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.depth_store import open_depth
from u6d_bench.datasets.synth import make_synthetic
from u6d_bench.evaluation.bop import localization, tables_of
from u6d_bench.evaluation.vsd_inputs import bop19_vsd
from u6d_bench.results import read_results


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vsdraw")
    root = make_synthetic(tmp / "u6dsyn", preset="tiny", scenes=1, frames=2, seed=5)
    rng = np.random.default_rng(0)
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for f in sorted((root / "test").glob("*/scene_gt.json")):
        doc = json.loads(f.read_text())
        for im, insts in doc.items():
            for g in insts:
                R = np.asarray(g["cam_R_m2c"], float)
                g["cam_R_m2c"] = np.round(R + rng.normal(scale=3e-3, size=9), 8).tolist()
                lines.append(f"{int(f.parent.name)},{im},{g['obj_id']},0.9,"
                             f"{' '.join(repr(x) for x in g['cam_R_m2c'])},"
                             f"{' '.join(repr(float(x)) for x in g['cam_t_m2c'])},0.5")
        f.write_text(json.dumps(doc))
    csv = tmp / "gt_u6dsyn-test.csv"
    csv.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the GT rotations repaired for the default tables
        bundle = build_bundle(open_dataset("synthetic", root), tmp / "b.u6d")
        res = read_results(csv, bundle=bundle)
    return bundle, res, len(lines) - 1


def _vsd_errors(bundle, res, monkeypatch) -> np.ndarray:
    """The (pairs, taus) VSD errors bop19_vsd computes (captured at average_recall)."""
    seen = {}
    real = bop.average_recall

    def capture(loc, errs, thresholds):
        seen["errs"] = np.asarray(errs)
        return real(loc, errs, thresholds)

    monkeypatch.setattr(bop, "average_recall", capture)
    tables = tables_of(bundle)
    loc = localization(tables, res)
    bop19_vsd(open_depth(bundle))(tables, res, loc)
    return seen["errs"]


def test_gt_copied_as_written_has_vsd_error_zero(case, monkeypatch):
    bundle, res, n = case
    assert n >= 4 and res.R_raw is not None
    off = np.abs(np.einsum("nji,njk->nik", res.R_raw, res.R_raw) - np.eye(3)).max()
    assert off > 1e-3  # the file's rotations are off orthonormal, as the GT's
    errs = _vsd_errors(bundle, res, monkeypatch)
    assert errs.shape[0] >= n
    # every estimate against its own GT instance: the same matrices rendered twice
    tables = tables_of(bundle)
    loc = localization(tables, res)
    p, gt = loc.pairs, tables.gt
    own = np.array([np.allclose(res.R_raw[e], gt["R"][g], atol=0) and
                    np.allclose(res.t_mm[e], gt["t_mm"][g], atol=0)
                    for e, g in zip(p.pair_est, p.pair_gt)])
    assert own.sum() >= n - 1  # (an instance outside the image has no pair to itself)
    assert np.abs(errs[own]).max() == 0.0


def test_the_nearest_rotation_would_not_give_zero(case, monkeypatch):
    bundle, res, _ = case
    projected = replace(res, R_raw=res.R.copy())  # what VSD rendered before issue 24
    errs = _vsd_errors(bundle, projected, monkeypatch)
    tables = tables_of(bundle)
    loc = localization(tables, res)
    p, gt = loc.pairs, tables.gt
    own = np.array([np.allclose(res.t_mm[e], gt["t_mm"][g], atol=0)
                    for e, g in zip(p.pair_est, p.pair_gt)])
    assert np.abs(errs[own]).max() > 1e-3
