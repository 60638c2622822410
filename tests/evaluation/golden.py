"""Golden ``scores.json`` files: the evaluator's output frozen before a refactor.

Two inputs, written once and committed under ``tests/data/golden/``:

- ``lmo``: the LM-O scene-2 test bundle (:mod:`tests.evaluation.lmo`) with a seeded result
  file made from its GT (noise, every third instance missing, duplicates, an
  object not in the split, dropped by ``skip_invalid_rows``), scored with every metric
  and with BOP19 (no VSD) and BOP24;
- ``demo``: the embedded demo's split (synthetic ``tiny``, seed 0) with the result file a
  demo run of ``dbscan-icp`` wrote, scored with the demo's defaults.

What varies with the machine and not with the numbers is normalised before comparing:
file paths (basenames kept), the package version, and the bundle id (checked to equal the
loaded bundle's ``sha256``, then blanked). Everything else must stay byte-identical.

Regenerate (only after a deliberate change of numbers, saying why in the commit)::

    python -m tests.evaluation.golden --write
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "golden"

#: name -> options passed to evaluate_file
CASES = {
    "lmo_default": ("lmo", {"skip_invalid_rows": True}),
    "lmo_all": ("lmo", {"metrics": ["ADD", "ADD-S", "IADD", "ACPD", "MCPD", "MSSD", "MSPD",
                                    "RE", "TE", "mssd_exact", "iadd_sampled30"],
                        "bop19": True, "bop24": True, "vsd": False,
                        "skip_invalid_rows": True}),
    "lmo_absolute": ("lmo", {"auc": "absolute", "max_threshold_m": 0.05,
                             "skip_invalid_rows": True}),
    "demo": ("demo", {}),
}


def lmo_estimates(bundle):
    """A seeded result table from the LM-O GT: ~5 mm / ~3 degree noise, gaps, extras."""
    from scipy.spatial.transform import Rotation

    from u6d_bench.records import ResultTable

    rng = np.random.default_rng(7)
    gt = bundle.gt
    keep = np.ones(len(gt), dtype=bool)
    keep[::3] = False  # every third instance missing
    idx = np.flatnonzero(keep)
    idx = np.concatenate([idx, idx[::5]])  # duplicates: extra estimates for a group
    n = len(idx)
    dR = Rotation.from_rotvec(rng.normal(0, np.deg2rad(3), (n, 3))).as_matrix()
    R = dR @ gt.R[idx]
    t = gt.t_m[idx] + rng.normal(0, 0.005, (n, 3))
    obj = gt.obj_id[idx].copy()
    obj[-3:] = 5  # estimates for an object without GT in the split
    score = rng.uniform(0, 1, n)
    score[:4] = 0.5  # ties
    return ResultTable(
        scene_id=gt.scene_id[idx], im_id=gt.im_id[idx], obj_id=obj,
        score=score, R=R, t_m=t, time_s=np.full(n, 0.25), line=np.zeros(n, dtype=np.int64),
    )


def demo_bundle(tmp: Path):
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.synth import make_synthetic

    tree = make_synthetic(tmp / "synth", preset="tiny", seed=0, object_set="novel")
    return build_bundle(open_dataset("synthetic", tree), tmp / "synthetic-tiny.u6d",
                        command="u6d-bench demo")


def normalised(scores: dict, bundle) -> str:
    """``scores.json`` text with the machine-dependent fields normalised (see above)."""
    from u6d_bench.evaluation.report import scores_json

    doc = json.loads(scores_json(scores))
    assert doc["bundle"]["sha256"] == bundle.sha256, "scores.json names another bundle"
    doc["bundle"]["sha256"] = ""
    doc["package_version"] = ""
    doc["bundle"]["built_with"] = ""
    for part in ("results", "bundle"):
        if doc[part].get("path"):
            doc[part]["path"] = Path(doc[part]["path"]).name
    return scores_json(doc)


def score_case(name: str, tmp: Path, bundles: dict) -> str:
    from u6d_bench.evaluation import evaluate_file

    kind, options = CASES[name]
    if kind not in bundles:
        if kind == "lmo":
            from tests.evaluation.lmo import cached_lmo_bundle

            bundles[kind] = cached_lmo_bundle()
        else:
            bundles[kind] = demo_bundle(tmp)
    bundle = bundles[kind]
    csv = GOLDEN / f"{kind}_results.csv"
    return normalised(evaluate_file(csv, bundle, **options).scores, bundle)


def write(demo_csv: str | None = None) -> None:
    import shutil
    import tempfile

    from tests.evaluation.lmo import cached_lmo_bundle
    from u6d_bench.results import write_results

    GOLDEN.mkdir(parents=True, exist_ok=True)
    write_results(GOLDEN / "lmo_results.csv", lmo_estimates(cached_lmo_bundle()))
    if demo_csv:
        shutil.copyfile(demo_csv, GOLDEN / "demo_results.csv")
    tmp = Path(tempfile.mkdtemp())
    bundles: dict = {}
    for name in CASES:
        (GOLDEN / f"{name}.scores.json").write_text(score_case(name, tmp, bundles))
        print("wrote", name)


if __name__ == "__main__":
    if "--write" in sys.argv:
        rest = [a for a in sys.argv[1:] if a != "--write"]
        write(rest[0] if rest else None)
