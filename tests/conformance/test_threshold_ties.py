"""Errors exactly on a threshold: decided as the toolkit decides them (issue 24 §2).

A "GT shifted by exactly k mm" estimate has an MSSD of k mm in exact arithmetic; the
toolkit computes it as ``(R_e x + t_e) - (R_g S x + (R_g t_S + t_g))`` and gets, e.g.,
12.000000000000007 (fails the 12 mm threshold), where the algebraically equal
``(R_e - R_g S) x + c`` gives 11.999999999999998 (passes). Two levels:

- ``bop_toolkit_order`` (the evaluator's slow exact path) against the toolkit's own
  ``pose_error`` / ``misc`` functions, in the toolkit's interpreter: bit for bit;
- ``eval_bop19_pose.py`` / ``eval_bop24_pose.py`` on such a file (shifts of exactly every
  mm threshold and of thresholds x diameter, and the same nudged by one or two ulps)
  against ``score_results``: every figure equal, ``==``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from u6d_bench.evaluation.bop import MSSD_MM_THRESHOLDS, MSSD_THRESHOLDS
from u6d_bench.metrics import bop_toolkit_order as T

from .bop_pipeline import run_script, threshold_scores, toolkit_copy
from .trees import K_LMO, lmo_like_tree

K = np.array(K_LMO).reshape(3, 3)
ENTRY = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 15.0, 0]}],
         "symmetries_discrete": [[1, 0, 0, 0, 0, -1, 0, 30.0, 0, 0, -1, 0, 0, 0, 0, 1]]}

CALL = """
from bop_toolkit_lib import pose_error, misc
syms = misc.get_symmetry_transformations(json.loads(inp["entry"]), 0.01)
out["sym_R"] = np.array([s["R"] for s in syms])
out["sym_t"] = np.array([s["t"] for s in syms])
m, p, c = [], [], []
for i in range(len(inp["R_e"])):
    Re, te = inp["R_e"][i], inp["t_e"][i].reshape(3, 1)
    Rg, tg = inp["R_g"][i], inp["t_g"][i].reshape(3, 1)
    m.append(pose_error.mssd(Re, te, Rg, tg, inp["pts"], syms))
    p.append(pose_error.mspd(Re, te, Rg, tg, inp["K"], inp["pts"], syms))
    c.append(np.linalg.norm(te - tg))
out["mssd"], out["mspd"], out["center"] = np.array(m), np.array(p), np.array(c)
"""


def _shifted_pairs(n: int, seed: int):
    """GT poses (raw, off orthonormal) and estimates = GT + exactly k mm, some nudged."""
    from u6d_bench.geometry.transforms import random_rotations

    rng = np.random.default_rng(seed)
    R_g = np.round(random_rotations(n, seed) + rng.normal(scale=1e-3, size=(n, 3, 3)), 8)
    t_g = np.round(np.stack([rng.uniform(-100, 100, n), rng.uniform(-80, 80, n),
                             rng.uniform(500, 1000, n)], 1), 6)
    t_e = t_g.copy()
    axis = rng.integers(0, 3, n)
    k = rng.choice(np.array(MSSD_MM_THRESHOLDS), n) * rng.choice([-1.0, 1.0], n)
    t_e[np.arange(n), axis] += k
    nudge = rng.integers(-2, 3, n)  # ulps
    for i in np.flatnonzero(nudge):
        v = t_e[i, axis[i]]
        for _ in range(abs(nudge[i])):
            v = np.nextafter(v, np.inf if nudge[i] > 0 else -np.inf)
        t_e[i, axis[i]] = v
    return R_g.copy(), t_e, R_g, t_g


def test_toolkit_order_is_the_toolkits_bit_for_bit(bop_toolkit):
    """Symmetry set, MSSD, MSPD and the centre distance: identical floats."""
    rng = np.random.default_rng(5)
    pts = np.round(rng.normal(size=(120, 3)) * 35.0, 4)
    R_e, t_e, R_g, t_g = _shifted_pairs(40, 7)
    # and ordinary estimates (rotation and translation errors)
    R_e[20:] = R_e[20:] @ T.rotation_matrix(0.03, [1.0, 2.0, 3.0])
    ref = bop_toolkit.call(CALL, entry=json.dumps(ENTRY), R_e=R_e, t_e=t_e, R_g=R_g,
                           t_g=t_g, pts=pts, K=K)
    syms = T.symmetry_transformations(ENTRY, 0.01)
    assert np.array_equal(np.array([s["R"] for s in syms]), ref["sym_R"])
    assert np.array_equal(np.array([s["t"] for s in syms]), ref["sym_t"])
    ours = np.array([[T.mssd_one(R_e[i], t_e[i], R_g[i], t_g[i], pts, syms),
                      T.mspd_one(R_e[i], t_e[i], R_g[i], t_g[i], K, pts, syms),
                      T.center_distance(t_e[i], t_g[i])] for i in range(len(R_e))])
    assert np.array_equal(ours[:, 0], ref["mssd"])
    assert np.array_equal(ours[:, 1], ref["mspd"])
    assert np.array_equal(ours[:, 2], ref["center"])
    # the inputs really sit on the thresholds: the toolkit's values are k to the last ulps
    k = np.abs(t_e - t_g).max(axis=1)[:20]
    assert (np.abs(ref["mssd"][:20] - k) < 1e-10).all()
    assert (ref["mssd"][:20] != k).any()


def test_the_algebraic_order_decides_shifted_estimates_otherwise(bop_toolkit):
    """Guards the suite: on GT + exactly k mm (no symmetry), ``(R_e - R_g) x + (t_e - t_g)``
    and the toolkit's order fall on different sides of k for some pairs, ours never."""
    rng = np.random.default_rng(6)
    pts = np.round(rng.normal(size=(200, 3)) * 35.0, 4)
    R_e, t_e, R_g, t_g = _shifted_pairs(400, 8)
    k = np.round(np.abs(t_e - t_g).max(axis=1))
    ref = bop_toolkit.call(CALL, entry="{}", R_e=R_e, t_e=t_e, R_g=R_g, t_g=t_g, pts=pts, K=K)
    D = np.einsum("bij,nj->bni", R_e - R_g, pts) + (t_e - t_g)[:, None]
    algebraic = np.sqrt(np.einsum("bni,bni->bn", D, D)).max(axis=1)
    assert ((algebraic < k) != (ref["mssd"] < k)).any()
    from u6d_bench.metrics.bop_errors import mssd_set

    fast = mssd_set(R_e, t_e, R_g, t_g, pts, np.eye(3)[None], np.zeros((1, 3)))
    assert np.abs(fast - ref["mssd"]).max() < 1e-12  # a few ulps: settled near thresholds


def _shifted_file(root) -> list[str]:
    """Per GT instance of the tree, estimates at GT + exactly k mm (and +- 1-2 ulps)."""
    rng = np.random.default_rng(3)
    info = json.loads((root / "models" / "models_info.json").read_text())
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for folder in sorted((root / "test").iterdir()):
        s = int(folder.name)
        gt = json.loads((folder / "scene_gt.json").read_text())
        for im in sorted(gt, key=int):
            for g in gt[im]:
                diam = float(info[str(g["obj_id"])]["diameter"])
                shifts = list(rng.choice(np.array(MSSD_MM_THRESHOLDS), 3, replace=False))
                shifts += [float(th) * diam for th in rng.choice(MSSD_THRESHOLDS, 2)]
                for k in shifts:
                    t = np.array(g["cam_t_m2c"], np.float64)
                    ax = int(rng.integers(0, 3))
                    t[ax] += float(k) * float(rng.choice([-1.0, 1.0]))
                    for _ in range(int(rng.integers(0, 3))):
                        t[ax] = np.nextafter(t[ax], float(rng.choice([-np.inf, np.inf])))
                    score = round(float(rng.uniform(0.05, 1.0)), 6)
                    # R exactly as scene_gt.json stores it: the toolkit reads the same floats
                    lines.append(f"{s},{int(im)},{g['obj_id']},{score!r},"
                                 f"{' '.join(repr(float(x)) for x in g['cam_R_m2c'])},"
                                 f"{' '.join(repr(float(x)) for x in t)},0.5")
    return lines


@pytest.fixture(scope="module")
def shifted(bop_toolkit, tmp_path_factory):
    import warnings

    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.evaluation import score_results

    tmp = tmp_path_factory.mktemp("bop-ties")
    bop_path, results, eval_path = tmp / "bop", tmp / "results", tmp / "eval"
    for d in (bop_path, results, eval_path):
        d.mkdir()
    facts = {"u6dties": lmo_like_tree(bop_path / "u6dties", seed=2)}
    copy = toolkit_copy(bop_toolkit.dir, tmp, facts)
    lines = _shifted_file(bop_path / "u6dties")
    result = "shift_u6dties-test.csv"
    (results / result).write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # spec-residual notes on decimated models
        bundle = build_bundle(open_dataset("bop", bop_path / "u6dties"), tmp / "ties.u6d")
    ours = score_results(results / result, bundle, metrics=["ADD"], bop19=True, bop24=True)
    tk = {script: run_script(bop_toolkit, copy, script, bop_path=bop_path,
                             results_path=results, eval_path=eval_path, result=result,
                             targets=targets)
          for script, targets in (("eval_bop19_pose.py", "test_targets_bop19.json"),
                                  ("eval_bop24_pose.py", "test_targets_bop24.json"))}
    return dict(ours=ours, tk=tk, eval_path=eval_path, result=result)


def test_gt_plus_exactly_k_mm_bop24_figures_equal(shifted):
    ours, tk = shifted["ours"]["bop24"], shifted["tk"]["eval_bop24_pose.py"]
    keys = [k for k in tk if k.startswith(("bop24_mAP", "bop25_mAP"))]
    assert {"bop24_mAP_mssd_mm", "bop25_mAP_mm", "bop24_mAP_mssd", "bop24_mAP_mspd"} <= set(keys)
    for key in keys:
        assert ours[key] == tk[key], (key, ours[key], tk[key])
    # per threshold and object, the toolkit's per-threshold AP files
    for err in ("mssd", "mspd"):
        files = threshold_scores(shifted["eval_path"], shifted["result"], f"error={err}_ntop=0")
        assert files
        mm = {k: f for k, f in files.items() if float(k.split("_")[0][3:]) >= 1}
        rel = {k: f for k, f in files.items() if float(k.split("_")[0][3:]) < 1}
        groups = [("mssd", rel), ("mssd_mm", mm)] if err == "mssd" else [("mspd", files)]
        for name, group in groups:
            assert len(group) == 10, name
            # in threshold order, as the script averages them
            ordered = [group[k] for k in sorted(group, key=lambda k: float(k.split("_")[0][3:]))]
            for obj, ap in ours["per_error"][name]["per_object"].items():
                assert ap == np.mean([f["scores"][obj] for f in ordered]), (name, obj)


def test_gt_plus_exactly_k_mm_bop19_figures_equal(shifted):
    ours, tk = shifted["ours"]["bop19"], shifted["tk"]["eval_bop19_pose.py"]
    for err in ("mssd", "mspd"):
        key = f"bop19_average_recall_{err}"
        assert ours[key] == tk[key], (key, ours[key], tk[key])
        files = threshold_scores(shifted["eval_path"], shifted["result"],
                                 f"error={err}_ntop=-1")
        ths = ours["per_error"][err]["thresholds"]
        assert ours["per_error"][err]["tp_counts"] == [
            files[f"th={t:.3f}_min-visib=-1.000"]["tp_count"] for t in ths]
    assert ours["bop19_average_time_per_image"] == tk["bop19_average_time_per_image"]


def test_the_file_sits_on_the_thresholds(shifted):
    """Guards the suite: the mm mAP is decided by ties (not every estimate passes or fails
    by a margin), so an order-of-operations change would move it."""
    ours = shifted["ours"]["bop24"]
    assert 0 < ours["bop24_mAP_mssd_mm"] < 1
    assert 0 < ours["bop24_mAP_mssd"] < 1
