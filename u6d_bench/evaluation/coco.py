"""2D detection and segmentation scored as BOP scores them (``scripts/eval_bop22_coco.py``).

The protocol is COCO's, computed by the field's own library (pycocotools' ``COCOeval``,
never rewritten here; ``pip install 'u6d-bench[coco]'``). What this module does is feed
it exactly what the toolkit feeds it, so that every figure is the toolkit's, bit for bit
(``tests/conformance/test_coco_toolkit.py`` runs the toolkit to prove it):

- the GT of ``calc_gt_coco.py`` (the bundle's ``coco/`` members,
  :mod:`u6d_bench.datasets.masks`): per image of ``test_targets_bop19.json`` every
  instance whose visible mask is not empty (and, for amodal boxes, whose full mask is not
  empty), segmentation = the visible mask as uncompressed RLE, ``area`` = its pixel
  count, ``bbox`` = the amodal box (``segm`` and ``bbox``) or the modal one (``bbox`` with
  ``bbox_type="modal"``), ``iscrowd`` 0, ``ignore`` = visib_fract < 0.1;
- scenes merged in the order of their first target, image and annotation ids offset by
  the running maximum + 1 (``pycoco_utils.merge_coco_annotations``): the order of images
  decides how tied scores of different images are ranked;
- the results of the target images only, scene by scene in that order, each scene's in
  file order, a record kept only where it has the task's field; ids offset likewise;
- ``COCO(gt).loadRes(results)``, ``COCOeval(gt, dt, task)`` with the default parameters
  over ``sorted(imgIds)``; empty results give -1 everywhere (the toolkit's IndexError
  path); the mean time per image over every image with a time, -1 if a record has none.

The toolkit runs BOP's fork of pycocotools (``MartinSmeyer/cocoapi``, its ``eval_coco``
extra), which differs from the released pycocotools in two places: ``COCO()`` takes a dict,
and ``COCOeval._prepare`` keeps each GT's ``ignore`` flag (its default,
``COCOAPI_ISCROWD_AS_IGNORE=0``) where the released one overwrites it with ``iscrowd``
(0), which would make BOP's flag for instances under 10 % visibility void. Here the
released library runs with :class:`the one step <_bop_cocoeval>` that restores the flag
after its ``_prepare``; nothing else of COCOeval is touched. A detection matched to an
ignored instance is then neither a true nor a false positive, and the instance is not
counted. Another fact the toolkit inherits: when the first result record has a
``bbox``, every detection's ``area`` (which decides its area range) is its box's, not its
mask's, also for ``segm``.

Beside the toolkit's figures: per-object AP (COCO's AP of each category: IoU
0.50:0.95, all areas, 100 detections) and, with ``resampling``, bootstrap intervals of
AP, AP50 and AP75 over images (or scenes).
"""

from __future__ import annotations

import contextlib
import io
import warnings

import numpy as np

from u6d_bench.errors import U6DError

#: the toolkit's names of ``COCOeval.stats``, in order
STAT_NAMES = ("AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large", "AR1", "AR10",
              "AR100", "AR_small", "AR_medium", "AR_large")
TIME_KEY = "bop22_average_time_per_image"
BBOX_TYPES = ("amodal", "modal")


#: the GT annotation key that carries BOP's ignore flag past the released COCOeval's
#: ``_prepare`` (which overwrites ``ignore``)
_BOP_IGNORE = "bop_ignore"


def _pycocotools():
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError:
        raise U6DError("2D scoring (--coco) needs pycocotools",
                       hint="pip install 'u6d-bench[coco]' (or pip install pycocotools).") from None
    return COCO, _bop_cocoeval(COCOeval)


def _bop_cocoeval(base):
    """COCOeval as BOP's fork runs it: each GT keeps its own ``ignore`` flag."""

    class BopCOCOeval(base):  # type: ignore[valid-type,misc]
        def _prepare(self):
            super()._prepare()
            for gts in self._gts.values():
                for g in gts:
                    if _BOP_IGNORE in g:  # the fork: ignore = the annotation's own flag
                        g["ignore"] = g[_BOP_IGNORE]

    return BopCOCOeval


def gt_dataset(gt, task: str, bbox_type: str = "amodal") -> tuple[dict, dict]:
    """The merged COCO GT the toolkit builds, and each evaluated image's merged id.

    Parameters
    ----------
    gt : CocoGT
        The bundle's 2D ground truth (:func:`u6d_bench.datasets.masks.load_coco_gt`).
    task : str
        ``segm`` or ``bbox``.
    bbox_type : str
        ``amodal`` (the toolkit's default; also what ``segm`` reads) or ``modal``.

    Returns
    -------
    dataset : dict
        ``images``, ``annotations``, ``categories`` for ``pycocotools.coco.COCO``.
    image_ids : dict
        ``(scene_id, im_id) -> merged image id``.
    """
    if bbox_type not in BBOX_TYPES:
        raise U6DError(f"unknown bbox type {bbox_type!r}", hint="use amodal or modal.")
    modal = task == "bbox" and bbox_type == "modal"
    keep = gt.ann["modal"] if modal else gt.ann["amodal"]
    boxes = gt.ann["bbox_modal"] if modal else gt.ann["bbox_amodal"]
    sizes = gt.image_sizes()
    evaluated = list(zip(gt.evaluated["scene_id"].tolist(), gt.evaluated["im_id"].tolist()))
    scenes: dict[int, set] = {}
    for s, i in evaluated:
        scenes.setdefault(s, set()).add(i)
    by_image: dict[tuple[int, int], list[int]] = {}
    for k, key in enumerate(zip(gt.ann["scene_id"].tolist(), gt.ann["im_id"].tolist())):
        by_image.setdefault(key, []).append(k)
    images: list[dict] = []
    anns: list[dict] = []
    ids: dict[tuple[int, int], int] = {}
    img_offset = ann_offset = 0
    for n, (s, ims) in enumerate(scenes.items()):
        if n:
            img_offset = max(im["id"] for im in images) + 1
            ann_offset = max(a["id"] for a in anns) + 1 if anns else 0
        seg_id = 1
        for i in sorted(ims):
            if (s, i) not in sizes:
                continue  # a target image without any GT (the toolkit lists none either)
            h, w = sizes[(s, i)]
            ids[(s, i)] = i + img_offset
            images.append({"id": i + img_offset, "file_name": f"{s:06d}/{i:06d}",
                           "width": w, "height": h})
            for k in by_image.get((s, i), []):
                if not keep[k]:
                    continue
                anns.append({"id": seg_id + ann_offset, "image_id": i + img_offset,
                             "category_id": int(gt.ann["obj_id"][k]), "iscrowd": 0,
                             "area": int(gt.ann["area"][k]),
                             "bbox": [int(v) for v in boxes[k]],
                             "segmentation": gt.segmentation(k), "width": w, "height": h,
                             "ignore": bool(gt.ann["ignore"][k]),
                             _BOP_IGNORE: bool(gt.ann["ignore"][k])})
                seg_id += 1
    cats = [{"id": int(o), "name": str(o), "supercategory": ""} for o in gt.obj_ids]
    return {"images": images, "annotations": anns, "categories": cats}, ids


def result_list(records: list[dict], gt, task: str, image_ids: dict) -> list[dict]:
    """The toolkit's merged result list: target images only, scene by scene in the
    targets' order, file order within a scene, merged image ids; records without the
    task's field left out."""
    field = "bbox" if task == "bbox" else "segmentation"
    per_scene: dict[int, list[dict]] = {}
    for r in records:
        if r.get(field) and (r["scene_id"], r["image_id"]) in image_ids:
            out = {"image_id": image_ids[(r["scene_id"], r["image_id"])],
                   "category_id": r["category_id"], "score": r["score"]}
            if "bbox" in r:
                out["bbox"] = list(r["bbox"])
            if task == "segm":
                out["segmentation"] = dict(r["segmentation"])
            per_scene.setdefault(r["scene_id"], []).append(out)
    order = list(dict.fromkeys(gt.evaluated["scene_id"].tolist()))
    return [r for s in order for r in per_scene.get(s, [])]


def average_time(records: list[dict]) -> float:
    """The toolkit's ``average_time_per_image``: the mean over images of their time,
    -1 when any record has no time (or a negative one)."""
    times: dict[tuple[int, int], float] = {}
    for r in records:
        t = r.get("time")
        if t is None or t < 0:
            return -1.0
        times.setdefault((r["scene_id"], r["image_id"]), t)
    return float(np.mean(list(times.values()))) if times else -1.0


def score_coco(records: list[dict], gt, task: str, bbox_type: str = "amodal",
               resampling_unit: str | None = None, n_resamples: int = 1000,
               seed: int = 0) -> dict:
    """COCO AP/AR of validated result records, as ``eval_bop22_coco.py`` computes them.

    Parameters
    ----------
    records : list[dict]
        :attr:`u6d_bench.results.coco_json.CocoReport.records`.
    gt : CocoGT
    task : str
        ``segm`` or ``bbox``.
    bbox_type : str
        ``amodal`` or ``modal`` boxes (``bbox`` only; ``segm`` reads the amodal files as
        the toolkit does).
    resampling_unit : str, optional
        ``image`` or ``scene``: add bootstrap intervals of AP, AP50 and AP75.
    n_resamples, seed : int
        The bootstrap's resamples and seed.

    Returns
    -------
    dict
        ``AP`` ... ``AR_large`` (fractions in [0, 1], or -1 as COCOeval reports an
        undefined one), ``bop22_average_time_per_image`` (s), ``per_object_AP``
        (``{obj_id: AP or None}``), counts, and ``confidence_intervals`` where asked.
    """
    COCO, COCOeval = _pycocotools()
    dataset, image_ids = gt_dataset(gt, task, bbox_type)
    results = result_list(records, gt, task, image_ids)
    out: dict = {"task": task, "bbox_type": bbox_type if task == "bbox" else "amodal",
                 "images": len(dataset["images"]), "gt_annotations": len(dataset["annotations"]),
                 "detections": len(results),
                 "detections_not_evaluated": len(records) - len(results)}
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # its means of empty slices
        coco_gt = COCO()  # the fork's COCO(dict), which the released one lacks
        coco_gt.dataset = dataset
        coco_gt.createIndex()
        try:
            coco_dt = coco_gt.loadRes(results)
            ev = COCOeval(coco_gt, coco_dt, task)
            ev.params.imgIds = sorted(coco_gt.getImgIds())
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
        except IndexError:  # no results: the toolkit reports -1 everywhere
            ev = None
    if ev is None:
        out.update({k: -1.0 for k in STAT_NAMES})
        out[TIME_KEY] = -1.0
        out["per_object_AP"] = {}
        return out
    out.update({k: float(v) for k, v in zip(STAT_NAMES, ev.stats)})
    out[TIME_KEY] = average_time(records)
    prec = ev.eval["precision"]  # (T, R, K, A, M)
    per = {}
    for k, oid in enumerate(ev.params.catIds):
        p = prec[:, :, k, 0, -1]
        per[str(oid)] = float(np.mean(p[p > -1])) if (p > -1).any() else None
    out["per_object_AP"] = per
    if resampling_unit is not None:
        out["confidence_intervals"] = bootstrap_ap(ev, dataset, image_ids, resampling_unit,
                                                   n_resamples, seed)
    return out


def _weighted_ap(tp: np.ndarray, w: np.ndarray, n_gt: np.ndarray, rec_thrs: np.ndarray
                 ) -> np.ndarray:
    """COCOeval's interpolated AP of detections in score order under weights (B, D)."""
    from u6d_bench.evaluation.bootstrap_ap import interpolated_ap

    B, D = w.shape
    out = np.full(B, np.nan)
    ok = n_gt > 0
    if D == 0:
        out[ok] = 0.0
        return out
    ctp = np.cumsum(w * tp, axis=1)
    cfp = np.cumsum(w * ~tp, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rc = ctp / n_gt[:, None]
        pr = ctp / (ctp + cfp + np.spacing(1))
    out[ok] = interpolated_ap(rc, pr, rec_thrs)[ok]
    return out


def bootstrap_ap(ev, dataset: dict, image_ids: dict, unit: str, n_resamples: int,
                 seed: int, level: float = 0.95) -> dict:
    """Percentile intervals of AP, AP50 and AP75 with images (or scenes) resampled.

    Resampling whole images keeps every detection's match (COCO matches per image), so
    a resample only weights each detection and GT instance by its image's draw count;
    the weighted accumulation is COCOeval's (score order, 101 recall points,
    interpolated precision), and with weights 1 gives its AP.
    """
    from u6d_bench.evaluation.bootstrap import resample_images

    if unit not in ("image", "scene"):
        raise U6DError(f"unknown resampling unit {unit!r}", hint="use image or scene.")
    img_of = {v: k for k, v in image_ids.items()}
    img_list = list(ev.params.imgIds)
    keys = [img_of[i] for i in img_list]
    scene = np.array([k[0] for k in keys], np.int64)
    im = np.array([k[1] for k in keys], np.int64) if unit == "image" else np.zeros(len(keys),
                                                                                   np.int64)
    res = resample_images(scene, im, n_resamples, seed)
    unit_of_img = res.image  # index of each image's unit
    p = ev.params
    n_img, n_area = len(img_list), len(p.areaRng)
    max_det = p.maxDets[-1]
    per_cat = []
    for k in range(len(p.catIds)):
        E = [ev.evalImgs[k * n_area * n_img + i] for i in range(n_img)]
        parts = [(e, j) for j, e in enumerate(E) if e is not None]
        if not parts:
            continue
        scores = np.concatenate([e["dtScores"][:max_det] for e, _ in parts])
        order = np.argsort(-scores, kind="mergesort")
        dtm = np.concatenate([e["dtMatches"][:, :max_det] for e, _ in parts], axis=1)[:, order]
        dtig = np.concatenate([e["dtIgnore"][:, :max_det] for e, _ in parts], axis=1)[:, order]
        det_unit = np.concatenate([np.full(len(e["dtScores"][:max_det]), unit_of_img[j])
                                   for e, j in parts])[order]
        gt_unit = np.concatenate([np.full(int((np.asarray(e["gtIgnore"]) == 0).sum()),
                                          unit_of_img[j]) for e, j in parts])
        per_cat.append((dtm, dtig, det_unit, gt_unit.astype(np.int64)))
    names = {"AP": slice(None), "AP50": slice(0, 1), "AP75": slice(5, 6)}
    draws: dict[str, list] = {n: [] for n in names}
    for counts in res.blocks():
        counts = counts.astype(np.float64)
        aps = []  # (cats, T, b)
        for dtm, dtig, det_unit, gt_unit in per_cat:
            n_gt = counts[:, gt_unit].sum(axis=1)
            w_all = counts[:, det_unit]
            aps.append([_weighted_ap((dtm[t] != 0)[~dtig[t]], w_all[:, ~dtig[t]], n_gt,
                                     np.asarray(p.recThrs)) for t in range(len(p.iouThrs))])
        a = np.array(aps)  # (K, T, b)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for n, sl in names.items():
                draws[n].append(np.nanmean(a[:, sl, :].reshape(-1, a.shape[-1]), axis=0))
    lo, hi = 100 * (1 - level) / 2, 100 * (1 + level) / 2
    out: dict = {}
    for n in names:
        x = np.concatenate(draws[n])
        x = x[np.isfinite(x)]
        out[n] = [float(np.percentile(x, lo)), float(np.percentile(x, hi))] if len(x) else None
    out["method"] = {"unit": unit, "resamples": int(n_resamples), "seed": int(seed),
                     "level": level, "interval": "percentile"}
    return out


class InvalidCocoFile(U6DError):
    """A COCO result file with errors: :attr:`report` lists them."""

    def __init__(self, report) -> None:
        self.report = report
        super().__init__(f"{report.path} is not a valid COCO result file "
                         f"({len(report.errors)} errors)",
                         hint=f"fix the records listed (u6d-eval {report.path} --coco "
                         f"{report.task} prints them).")


def evaluate_coco_file(path, bundle, task: str, *, bbox_type: str = "amodal",
                       skip_invalid: bool = False, ci: bool = False, n_resamples: int = 1000,
                       seed: int = 0, data: bytes | None = None,
                       max_bytes: int | None = None) -> tuple[object, dict]:
    """Validate a BOP COCO result file against a bundle and score it.

    Parameters
    ----------
    path : str or Path
        ``.json`` or ``.json.gz``.
    bundle : Bundle
        Built with its 2D ground truth (:mod:`u6d_bench.datasets.masks`).
    task : str
        ``segm`` or ``bbox``.
    bbox_type : str
        ``amodal`` or ``modal`` (``bbox``).
    skip_invalid : bool
        Score the valid records of a file with errors (the count dropped is in the
        scores) instead of refusing it.
    ci : bool
        Add bootstrap intervals of AP, AP50, AP75, resampling images and, separately,
        scenes.
    data : bytes, optional
        The file's content, already read.
    max_bytes : int, optional
        Bound on the JSON text (default :data:`~u6d_bench.results.coco_json.DEFAULT_MAX_BYTES`).

    Returns
    -------
    (CocoReport, dict)
        The validation report and :func:`score_coco`'s scores.

    Raises
    ------
    InvalidCocoFile
        Errors, unless ``skip_invalid`` (a whole-file error always).
    """
    from u6d_bench.datasets.masks import load_coco_gt
    from u6d_bench.results.coco_json import DEFAULT_MAX_BYTES, read_coco_results

    _pycocotools()  # a missing extra fails before any reading
    gt = load_coco_gt(bundle)
    report = read_coco_results(path, task=task, image_sizes=gt.image_sizes(),
                               obj_ids=gt.obj_ids, data=data,
                               max_bytes=max_bytes or DEFAULT_MAX_BYTES)
    records = report.records
    if records is None or (report.errors and (report.fatal or not skip_invalid)):
        raise InvalidCocoFile(report)
    scores = score_coco(records, gt, task, bbox_type)
    scores["records"] = report.n_records
    scores["records_dropped_invalid"] = report.n_records - len(records)
    scores["bundle"] = bundle.sha256
    if ci and scores.get("AP", -1) >= 0:
        # one scene resampled is the same scene every time: no interval, said so
        n_scenes = len({k[0] for k in gt.image_sizes()})
        units = ("image", "scene") if n_scenes >= 2 else ("image",)
        scores["confidence_intervals"] = {
            unit: score_coco(records, gt, task, bbox_type, resampling_unit=unit,
                             n_resamples=n_resamples, seed=seed)["confidence_intervals"]
            for unit in units}
        if n_scenes < 2:
            scores["confidence_intervals"]["scene"] = {
                "method": {"unit": "scene", "skipped": "the split has 1 scene: resampling "
                           "scenes gives no interval"}}
    return report, scores


def format_coco_table(scores: dict) -> str:
    """The toolkit's figures (and intervals) as a small text table."""
    ci = scores.get("confidence_intervals", {})
    lines = [f"COCO {scores['task']}" + (f" ({scores['bbox_type']} boxes)"
                                          if scores["task"] == "bbox" else "")
             + f": {scores['detections']} detections, {scores['gt_annotations']} GT "
             f"annotations, {scores['images']} images"]
    for k in STAT_NAMES:
        extra = ""
        for unit, block in ci.items():
            iv = block.get(k) if isinstance(block, dict) else None
            if iv:
                extra += f"   {unit} 95% [{iv[0]:.4f}, {iv[1]:.4f}]"
        lines.append(f"  {k:<10} {scores[k]:8.4f}{extra}")
    lines.append(f"  {TIME_KEY}: {scores[TIME_KEY]:.4f} s")
    per = scores.get("per_object_AP", {})
    if per:
        lines.append("  per-object AP: " + ", ".join(
            f"{o}: {'-' if v is None else f'{v:.4f}'}" for o, v in per.items()))
    return "\n".join(lines)
