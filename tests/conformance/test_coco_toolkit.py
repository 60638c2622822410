"""2D detection / segmentation: the toolkit's calc_gt_coco.py + eval_bop22_coco.py against
``u6d-eval --coco``, on the same tree and the same result files.

The tree (``trees.lmo_like_tree`` + ``coco_tree.add_masks``) and the detections
(``coco_tree.coco_results``) hold ties, an image without GT, detections of absent objects,
more than 100 detections in an image, tiny masks, instances under 10 % visibility, an
empty visible mask and an empty full mask. The same library (pycocotools) computes both
sides, so every figure must be equal bit for bit: segm (records with and without boxes),
bbox with amodal and with modal boxes; per-object AP against COCOeval run on one
category at a time; and the bundle built from the toolkit's own scene_gt_coco.json files
(no mask images) gives the same figures.

The toolkit evaluates with BOP's fork of pycocotools (``MartinSmeyer/cocoapi``, the
toolkit's ``eval_coco`` extra). Where the toolkit's interpreter has the fork, it runs
as installed; where it has the released pycocotools (a registry package, what ``.ci/run``
installs), the test runs a copy of it with the fork's two changes, applied by exact
replacement (the replaced lines must be there): ``COCO()`` accepts a dict, and
``COCOeval._prepare`` keeps each GT's ``ignore`` flag instead of overwriting it with
``iscrowd`` (the fork's default, ``COCOAPI_ISCROWD_AS_IGNORE=0``). Nothing else differs
between the two (their accumulate, summarize, loadRes and matching are the same code).
"""

from __future__ import annotations

import json
import shutil
import warnings

import pytest

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.evaluation.coco import STAT_NAMES, TIME_KEY, evaluate_coco_file

from .bop_pipeline import toolkit_copy
from .coco_tree import CROWDED_IMAGE, EMPTY_IMAGE, add_masks, coco_results
from .trees import lmo_like_tree

pytest.importorskip("pycocotools")
NAME = "u6dcoco"
#: (result file, ann_type, bbox_type)
RUNS = (("withbox_u6dcoco-test.json", "segm", "amodal"),
        ("nobox_u6dcoco-test.json", "segm", "amodal"),
        ("withbox_u6dcoco-test.json", "bbox", "amodal"),
        ("withbox_u6dcoco-test.json", "bbox", "modal"))

_FORK_EDITS = {
    "coco.py": ("""            with open(annotation_file, 'r') as f:
                dataset = json.load(f)
""", """            if isinstance(annotation_file, str):
                with open(annotation_file, 'r') as f:
                    dataset = json.load(f)
            else:
                dataset = annotation_file
"""),
    "cocoeval.py": ("""            gt['ignore'] = 'iscrowd' in gt and gt['iscrowd']
""", """            gt['iscrowd'] = 'iscrowd' in gt and gt['iscrowd']
"""),
}
_FIND = """
import inspect, os
import pycocotools.cocoeval as ce
out["fork"] = int("COCOAPI_ISCROWD_AS_IGNORE" in inspect.getsource(ce))
out["dir"] = os.path.dirname(ce.__file__)
"""


def _pycocotools_as_bop_runs_it(bop_toolkit, tmp) -> str:
    """"" where the toolkit's interpreter has BOP's fork; else a folder holding a copy of
    its released pycocotools with the fork's two changes (module docstring)."""
    found = bop_toolkit.call(_FIND)
    if int(found["fork"]):
        return ""
    dst = tmp / "pycoco-bop" / "pycocotools"
    shutil.copytree(str(found["dir"]), dst, ignore=shutil.ignore_patterns("__pycache__"))
    for name, (old, new) in _FORK_EDITS.items():
        text = (dst / name).read_text()
        assert text.count(old) == 1, f"pycocotools' {name} changed: the fork's edit fails"
        (dst / name).write_text(text.replace(old, new))
    return str(dst.parent)


_RUNNER = """
import os, runpy, sys
if inp["pycoco"]:
    sys.path.insert(0, inp["pycoco"])
sys.path.insert(0, inp["copy"])
os.environ["BOP_PATH"] = inp["bop_path"]

def run(script, args):
    for k in list(sys.modules):
        if k.startswith("bop_toolkit_lib"):
            del sys.modules[k]
    saved = sys.argv
    sys.argv = [script] + args
    try:
        return runpy.run_path(script, run_name="__main__")
    finally:
        sys.argv = saved

scripts = os.path.join(inp["copy"], "scripts")
for bt in ("amodal", "modal"):
    run(os.path.join(scripts, "calc_gt_coco.py"),
        ["--dataset", inp["name"], "--dataset_split", "test", "--bbox_type", bt,
         "--datasets_path", inp["bop_path"]])
from pycocotools.cocoeval import COCOeval
for n, (res, ann, bt) in enumerate(inp["runs"]):
    g = run(os.path.join(scripts, "eval_bop22_coco.py"),
            ["--result_filenames=" + res, "--results_path=" + inp["results_path"],
             "--eval_path=" + inp["eval_path"], "--ann_type=" + ann, "--bbox_type=" + bt])
    if n == 0:  # per-object AP: COCOeval on one category at a time
        for cat in sorted(g["cocoGt"].getCatIds()):
            e = COCOeval(g["cocoGt"], g["cocoDt"], ann)
            e.params.imgIds = sorted(g["cocoGt"].getImgIds())
            e.params.catIds = [cat]
            e.evaluate(); e.accumulate(); e.summarize()
            out["cat_%d" % cat] = e.stats[0]
out["rc"] = 0
"""


@pytest.fixture(scope="module")
def coco_runs(bop_toolkit, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("coco-conf")
    bop_path, results, eval_path = tmp / "bop", tmp / "results", tmp / "eval"
    for d in (bop_path, results, eval_path):
        d.mkdir()
    tree = bop_path / NAME
    facts = lmo_like_tree(tree)
    made = add_masks(tree)
    for fname, with_bbox in (("withbox", True), ("nobox", False)):
        recs = coco_results(tree, with_bbox=with_bbox)
        (results / f"{fname}_{NAME}-test.json").write_text(json.dumps(recs))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bundle = build_bundle(open_dataset("bop", tree), tmp / "masks.u6d")
    copy = toolkit_copy(bop_toolkit.dir, tmp, {NAME: facts})
    pycoco = _pycocotools_as_bop_runs_it(bop_toolkit, tmp)
    out = bop_toolkit.call(_RUNNER, copy=str(copy), bop_path=str(bop_path), name=NAME,
                           pycoco=pycoco,
                           results_path=str(results), eval_path=str(eval_path),
                           runs=[list(r) for r in RUNS], timeout=900)
    assert int(out["rc"]) == 0
    tk = {}
    for res, ann, bt in RUNS:
        stem = res.split(".")[0]
        f = f"scores_bop22_coco_{ann}" + ("_modal" if ann == "bbox" and bt == "modal" else "")
        tk[(res, ann, bt)] = json.loads((eval_path / stem / f"{f}.json").read_text())
    # the same tree without mask images, with the toolkit's scene_gt_coco(_modal).json
    shipped = tmp / "shipped" / NAME
    shutil.copytree(tree, shipped, symlinks=True)
    for sdir in (shipped / "test").iterdir():
        shutil.rmtree(sdir / "mask")
        shutil.rmtree(sdir / "mask_visib")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bundle_shipped = build_bundle(open_dataset("bop", shipped), tmp / "shipped.u6d")
    per_cat = {int(k[4:]): float(v) for k, v in out.items() if k.startswith("cat_")}
    return dict(tk=tk, bundle=bundle, shipped=bundle_shipped, results=results, made=made,
                per_cat=per_cat)


@pytest.mark.parametrize("run", RUNS, ids=["segm", "segm-nobox", "bbox-amodal", "bbox-modal"])
def test_every_figure_equals_eval_bop22_coco(coco_runs, run):
    res, ann, bt = run
    tk = coco_runs["tk"][run]
    for which in ("bundle", "shipped"):
        _, ours = evaluate_coco_file(coco_runs["results"] / res, coco_runs[which], ann,
                                     bbox_type=bt)
        for k in STAT_NAMES:
            assert ours[k] == tk[k], (which, k, ours[k], tk[k])
        assert ours[TIME_KEY] == tk["average_time_per_image"], which
    # not trivial: every figure is a real number, several differ from one another
    assert all(0 <= tk[k] <= 1 for k in STAT_NAMES if tk[k] != -1)
    assert len({round(tk[k], 6) for k in STAT_NAMES}) > 6


def test_per_object_ap_equals_cocoeval_per_category(coco_runs):
    _, ours = evaluate_coco_file(coco_runs["results"] / RUNS[0][0], coco_runs["bundle"], "segm")
    assert coco_runs["per_cat"]
    for cat, ap in coco_runs["per_cat"].items():
        mine = ours["per_object_AP"][str(cat)]
        assert (mine if mine is not None else -1.0) == ap, cat


def test_the_inputs_hold_every_edge_case(coco_runs):
    """Guards the suite: the cases it claims are in the data."""
    from u6d_bench.datasets.masks import load_coco_gt

    gt = load_coco_gt(coco_runs["bundle"])
    made = coco_runs["made"]
    assert made["empty_visib"] and made["empty_full"] and made["tiny"]
    assert gt.ann["ignore"].any() and not gt.ann["ignore"].all()  # visib_fract < 0.1
    assert (gt.ann["modal"] != gt.ann["amodal"]).any()
    area = gt.ann["area"][gt.ann["modal"]]
    assert area.min() <= 4 and (area < 32**2).any() and (area > 96**2).any()
    per_image = {(int(s), int(i)) for s, i, m in zip(gt.ann["scene_id"], gt.ann["im_id"],
                                                     gt.ann["modal"]) if m}
    assert EMPTY_IMAGE not in per_image
    recs = json.loads((coco_runs["results"] / RUNS[0][0]).read_text())
    crowded = [r for r in recs if (r["scene_id"], r["image_id"]) == CROWDED_IMAGE]
    assert len(crowded) > 100
    assert len({r["score"] for r in recs}) < len(recs) / 10  # ties
