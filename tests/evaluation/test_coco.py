"""2D scoring (``u6d-eval --coco``): the bundle's masks, the COCO JSON validator, the
scores and their intervals, on a small synthetic tree (the toolkit comparison itself is
``tests/conformance/test_coco_toolkit.py``)."""

from __future__ import annotations

import gzip
import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

from u6d_bench.errors import U6DError, U6DWarning

pytest.importorskip("pycocotools")


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.synth.generate import make_synthetic

    tmp = tmp_path_factory.mktemp("coco")
    root = tmp / "syn"
    make_synthetic(root, preset="tiny", seed=3, scenes=2, frames=2, noise=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bundle = build_bundle(open_dataset("synthetic", root), tmp / "syn.u6d")
    return {"root": root, "bundle": bundle, "tmp": tmp}


def _gt(synth):
    from u6d_bench.datasets.masks import load_coco_gt

    return load_coco_gt(synth["bundle"])


def _perfect(gt, drop=()):
    """One detection per visible GT mask: its own mask and box."""
    from u6d_bench.geometry.rle import counts_to_string

    out = []
    for k in range(len(gt.ann["obj_id"])):
        if not gt.ann["amodal"][k] or k in drop:
            continue
        seg = gt.segmentation(k)
        out.append({"scene_id": int(gt.ann["scene_id"][k]), "image_id": int(gt.ann["im_id"][k]),
                    "category_id": int(gt.ann["obj_id"][k]), "score": 0.5 + 0.01 * (k % 7),
                    "bbox": [float(v) for v in gt.ann["bbox_amodal"][k]],
                    "segmentation": {"counts": counts_to_string(np.array(seg["counts"])),
                                     "size": seg["size"]}, "time": 0.25})
    return out


def _write(path, recs):
    path.write_text(json.dumps(recs))
    return path


def test_bundle_masks_are_the_tree_masks(synth):
    from PIL import Image

    gt = _gt(synth)
    assert gt.ann["modal"].sum() > 5
    for k in range(len(gt.ann["obj_id"])):
        s, i, g = (int(gt.ann[c][k]) for c in ("scene_id", "im_id", "gt_id"))
        sdir = synth["root"] / "test" / f"{s:06d}"
        vis = np.asarray(Image.open(sdir / "mask_visib" / f"{i:06d}_{g:06d}.png")) > 0
        full = np.asarray(Image.open(sdir / "mask" / f"{i:06d}_{g:06d}.png")) > 0
        c = np.array(gt.segmentation(k)["counts"])
        flat = np.repeat(np.arange(len(c)) % 2 == 1, c)
        assert (flat.reshape(vis.shape, order="F") == vis).all()
        assert gt.ann["area"][k] == vis.sum()
        if vis.any():
            ys, xs = np.nonzero(vis)
            assert list(gt.ann["bbox_modal"][k]) == [xs.min(), ys.min(), xs.max() - xs.min() + 1,
                                                     ys.max() - ys.min() + 1]
        if full.any():
            ys, xs = np.nonzero(full)
            assert gt.ann["bbox_amodal"][k][:2].tolist() == [xs.min(), ys.min()]
        assert gt.ann["amodal"][k] == (vis.any() and full.any())


def test_without_masks_builds_and_says_2d_is_unavailable(synth, tmp_path):
    import shutil

    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.masks import load_coco_gt

    tree = tmp_path / "nomask"
    shutil.copytree(synth["root"], tree)
    for d in (tree / "test").iterdir():
        shutil.rmtree(d / "mask_visib")
    with pytest.warns(U6DWarning, match="will not support 2D scoring"):
        b = build_bundle(open_dataset("synthetic", tree), tmp_path / "b.u6d")
    assert b.manifest["coco_gt"].startswith("not stored: no mask_visib/")
    with pytest.raises(U6DError, match="no 2D ground truth") as e:
        load_coco_gt(b)
    assert "rebuild" in e.value.hint
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b2 = build_bundle(open_dataset("synthetic", synth["root"]), tmp_path / "c.u6d",
                          with_masks=False)
    assert b2.manifest["coco_gt"] == "not stored: built with --no-masks"
    with pytest.raises(U6DError, match="--no-masks"):
        load_coco_gt(b2)


def test_perfect_detections_score_one_and_time_is_the_mean(synth, tmp_path):
    from u6d_bench.evaluation.coco import evaluate_coco_file

    recs = _perfect(_gt(synth))
    for task in ("segm", "bbox"):
        _, s = evaluate_coco_file(_write(tmp_path / "r.json", recs), synth["bundle"], task)
        assert s["AP"] == pytest.approx(1.0) and s["AR100"] == pytest.approx(1.0)
        assert s["bop22_average_time_per_image"] == 0.25
        assert all(v is None or v == pytest.approx(1.0) for v in s["per_object_AP"].values())
    recs[0].pop("time")
    _, s = evaluate_coco_file(_write(tmp_path / "r.json", recs), synth["bundle"], "segm")
    assert s["bop22_average_time_per_image"] == -1.0


def test_bop_ignore_flag_is_honoured(synth, tmp_path):
    """An ignored GT is not counted (BOP's fork); the released pycocotools would count it
    as missed and give AP < 1."""
    from u6d_bench.evaluation.coco import score_coco

    gt = _gt(synth)
    k = int(np.flatnonzero(gt.ann["amodal"])[0])
    flags = gt.ann["ignore"].copy()
    flags[k] = True
    ignored = replace(gt, ann={**gt.ann, "ignore": flags})
    recs = _perfect(gt, drop={k})
    assert score_coco(recs, ignored, "segm")["AP"] == pytest.approx(1.0)
    assert score_coco(recs, gt, "segm")["AP"] < 0.999


def test_gzip_and_uncompressed_rle_give_the_same_scores(synth, tmp_path):
    from u6d_bench.evaluation.coco import evaluate_coco_file

    gt = _gt(synth)
    recs = _perfect(gt)
    plain = evaluate_coco_file(_write(tmp_path / "a.json", recs), synth["bundle"], "segm")[1]
    gz = tmp_path / "a.json.gz"
    gz.write_bytes(gzip.compress(json.dumps(recs).encode()))
    assert evaluate_coco_file(gz, synth["bundle"], "segm")[1]["AP"] == plain["AP"]
    for r, k in zip(recs, np.flatnonzero(gt.ann["amodal"])):
        r["segmentation"] = gt.segmentation(int(k))
        del r["bbox"]
    rep, s = evaluate_coco_file(_write(tmp_path / "u.json", recs), synth["bundle"], "segm")
    assert s["AP"] == plain["AP"]
    assert {w.kind for w in rep.warnings} == {"rle-uncompressed"}


@pytest.mark.parametrize("edit, kind, field", [
    (lambda r: r["segmentation"].update(counts=r["segmentation"]["counts"][:-3] + "~~~"),
     "rle", "segmentation.counts"),
    (lambda r: r["segmentation"].update(counts=r["segmentation"]["counts"][:-2]), "rle",
     "segmentation.counts"),
    (lambda r: r["segmentation"].update(size=r["segmentation"]["size"][::-1]), "rle-size",
     "segmentation.size"),
    (lambda r: r.update(bbox=[700.0, 10.0, 5.0, 5.0]), "bbox-outside", "bbox"),
    (lambda r: r.update(bbox=[1.0, 2.0, -3.0, 4.0]), "bbox", "bbox"),
    (lambda r: r.update(category_id=999), "unknown-category", "category_id"),
    (lambda r: r.update(image_id=9999), "unknown-image", "image_id"),
    (lambda r: r.update(im_id=r.pop("image_id")), "missing", "image_id"),
    (lambda r: r.update(score=float("nan")), "type", "score"),
    (lambda r: r.update(scene_id=1.0), "type", "scene_id"),
    (lambda r: r.pop("segmentation"), "missing", "segmentation"),
    (lambda r: r.update(time=99.0), "time", "time"),
])
def test_malformed_records_get_located_errors(synth, tmp_path, edit, kind, field):
    from u6d_bench.evaluation.coco import InvalidCocoFile, evaluate_coco_file

    recs = _perfect(_gt(synth))
    edit(recs[3])
    with pytest.raises(InvalidCocoFile) as e:
        evaluate_coco_file(_write(tmp_path / "bad.json", recs), synth["bundle"], "segm")
    rep = e.value.report
    hits = [p for p in rep.errors if p.kind == kind]
    assert hits and hits[0].line == 4 and hits[0].column == field and hits[0].fix
    assert "record 4" in rep.format()
    # --skip-invalid-rows scores the rest and says how many were dropped
    _, s = evaluate_coco_file(tmp_path / "bad.json", synth["bundle"], "segm", skip_invalid=True)
    assert s["records_dropped_invalid"] == 1


def test_wrong_id_scheme_is_named(synth, tmp_path):
    from u6d_bench.evaluation.coco import InvalidCocoFile, evaluate_coco_file

    recs = _perfect(_gt(synth))
    for r in recs:
        r["image_id"] += 1
    with pytest.raises(InvalidCocoFile) as e:
        evaluate_coco_file(_write(tmp_path / "ids.json", recs), synth["bundle"], "segm")
    scheme = [p for p in e.value.report.errors if p.kind == "id-scheme"]
    assert scheme and "1-based" in scheme[0].message


@pytest.mark.parametrize("text, kind", [
    ("[" * 200_000 + "]" * 200_000, "json"),
    ('{"scene_id": 1}', "not-a-list"),
    ("[]", "empty"),
    ('[{"scene_id": 1,', "json"),
])
def test_malformed_files_are_refused_whole(synth, tmp_path, text, kind):
    from u6d_bench.evaluation.coco import InvalidCocoFile, evaluate_coco_file

    (tmp_path / "f.json").write_text(text)
    with pytest.raises(InvalidCocoFile) as e:
        evaluate_coco_file(tmp_path / "f.json", synth["bundle"], "segm", skip_invalid=True)
    assert e.value.report.fatal and e.value.report.errors[0].kind == kind


def test_size_bound_and_rle_length_bound(synth, tmp_path):
    from u6d_bench.evaluation.coco import InvalidCocoFile, evaluate_coco_file

    recs = _perfect(_gt(synth))
    path = _write(tmp_path / "big.json", recs)
    with pytest.raises(U6DError, match="more than 1000 bytes"):
        evaluate_coco_file(path, synth["bundle"], "segm", max_bytes=1000)
    h, w = recs[0]["segmentation"]["size"]
    recs[0]["segmentation"]["counts"] = "0" * (8 * (h * w + 1))
    with pytest.raises(InvalidCocoFile) as e:
        evaluate_coco_file(_write(path, recs), synth["bundle"], "segm")
    assert "longer than any mask" in e.value.report.errors[0].message


def test_mixed_boxes_in_segm_are_refused(synth, tmp_path):
    from u6d_bench.evaluation.coco import InvalidCocoFile, evaluate_coco_file

    recs = _perfect(_gt(synth))
    del recs[2]["bbox"]
    with pytest.raises(InvalidCocoFile) as e:
        evaluate_coco_file(_write(tmp_path / "m.json", recs), synth["bundle"], "segm")
    assert e.value.report.errors[0].kind == "bbox-mixed"


def test_bootstrap_with_unit_weights_is_cocoeval_and_brackets_ap(synth, tmp_path):
    import contextlib
    import io

    from pycocotools.coco import COCO

    from u6d_bench.evaluation.coco import (
        _pycocotools,
        _weighted_ap,
        gt_dataset,
        result_list,
        score_coco,
    )

    gt = _gt(synth)
    rng = np.random.default_rng(0)
    recs = _perfect(gt)
    for r in recs:  # noisy scores and some wrong boxes: an AP strictly inside (0, 1)
        r["score"] = float(rng.choice([0.2, 0.4, 0.6]))
        if rng.uniform() < 0.4:
            r["bbox"] = [r["bbox"][0] + 15, r["bbox"][1], r["bbox"][2], r["bbox"][3]]
    s = score_coco(recs, gt, "bbox", resampling_unit="image", n_resamples=200)
    lo, hi = s["confidence_intervals"]["AP"]
    assert lo <= s["AP"] <= hi and lo < hi
    # weights 1: the weighted accumulation gives COCOeval's AP of every category and IoU
    dataset, ids = gt_dataset(gt, "bbox")
    _, Ev = _pycocotools()
    with contextlib.redirect_stdout(io.StringIO()):
        cg = COCO()
        cg.dataset = dataset
        cg.createIndex()
        ev = Ev(cg, cg.loadRes(result_list(recs, gt, "bbox", ids)), "bbox")
        ev.evaluate()
        ev.accumulate()
    p = ev.params
    n_img = len(p.imgIds)
    for k in range(len(p.catIds)):
        E = [e for e in ev.evalImgs[k * 4 * n_img:(k * 4 + 1) * n_img] if e is not None]
        if not E:
            continue
        sc = np.concatenate([e["dtScores"][:100] for e in E])
        o = np.argsort(-sc, kind="mergesort")
        dtm = np.concatenate([e["dtMatches"][:, :100] for e in E], axis=1)[:, o]
        ig = np.concatenate([e["dtIgnore"][:, :100] for e in E], axis=1)[:, o]
        npig = sum(int((np.asarray(e["gtIgnore"]) == 0).sum()) for e in E)
        for t in range(10):
            sel = ~ig[t].astype(bool)
            mine = _weighted_ap((dtm[t] != 0)[sel], np.ones((1, int(sel.sum()))),
                                np.array([float(npig)]), np.asarray(p.recThrs))[0]
            ref = ev.eval["precision"][t, :, k, 0, -1]
            assert mine == pytest.approx(ref.mean(), abs=1e-12)


def test_cli_scores_and_refuses(synth, tmp_path):
    from click.testing import CliRunner

    from u6d_bench.cli.eval import main

    good = _write(tmp_path / "m_syn-test.json", _perfect(_gt(synth)))
    r = CliRunner().invoke(main, [str(good), "--bundle", str(synth["bundle"].path),
                                  "--coco", "segm", "--out", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "out" / "scores_coco_segm.json").read_text())
    assert doc["AP"] == pytest.approx(1.0) and "AP_small" in doc
    recs = _perfect(_gt(synth))
    recs[1]["category_id"] = 12345
    bad = _write(tmp_path / "bad.json", recs)
    r = CliRunner().invoke(main, [str(bad), "--bundle", str(synth["bundle"].path),
                                  "--coco", "bbox", "--bbox-type", "modal"])
    assert r.exit_code == 1
    assert "record 2: error [category_id]: unknown category" in r.output
    assert "Traceback" not in r.output
