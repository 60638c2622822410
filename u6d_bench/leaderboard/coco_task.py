"""The 2D task of a split (issue 26 §5): BOP COCO result uploads, scored and ranked by AP.

A split registered with ``u6d-leaderboard add-split --task segm|bbox`` stores the task as
its ranking metric (``Split.rank_by`` = ``segm`` or ``bbox``: a 2D split is ranked by the
COCO AP of its task and by nothing else), so the worker's claim, the stored ranking and
the egress need no second switch. Uploads are BOP's COCO result JSON (``.json`` or
``.json.gz``), spooled by the same bounded gunzip as CSV uploads
(:func:`u6d_bench.leaderboard.scoring.spool_upload`), then:

- bounded before parsing: at most :data:`MAX_RECORDS_PER_IMAGE` records per image of the
  split, and a worst-case estimate of the parsed objects' memory (every ``{``, ``[`` and
  ``,`` counted as one Python object of :data:`BYTES_PER_ITEM`) under
  :data:`MAX_PARSE_BYTES`, so ``[{},{},...]`` cannot turn 1 GB of text into 20 GB of
  dicts; nesting deeper than JSON's recursion guard and RLEs longer than their mask can
  need are refused by the reader (:func:`u6d_bench.results.coco_json.read_coco_results`);
- validated with the record-numbered errors of ``u6d-eval --coco`` (``line`` = record);
- scored by the worker exactly as ``u6d-eval --coco TASK`` scores
  (:func:`u6d_bench.evaluation.coco.evaluate_coco_file`), the AP stored as
  ``Submission.coco_ap`` (percent) and ranked by it; on a hidden-GT split every COCO
  figure is rounded to 1e-4 (0.01 %) by :func:`coarsen`, which
  :func:`u6d_bench.leaderboard.egress.coarsen` calls.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from u6d_bench.errors import U6DError

#: a split's 2D tasks: key (its ``rank_by``) -> label of the ranked figure
TASKS = {"segm": "segm AP", "bbox": "bbox AP"}
#: the submission column of the ranked AP (percent)
COLUMN = "coco_ap"
#: the scores dict's block of a 2D submission
BLOCK = "coco"
#: records per image of the split an upload may hold (BOP keeps the top 100 per image
#: per category; a split of N images takes at most N x this)
MAX_RECORDS_PER_IMAGE = 10_000
#: worst-case memory of the parsed JSON an upload may need before it is parsed
MAX_PARSE_BYTES = 2 * 1024**3
#: what one JSON container or scalar costs once parsed, at most (an empty dict: 64 B)
BYTES_PER_ITEM = 64
#: decimals of a COCO figure (a fraction, 0..1) on a hidden-GT split: 0.01 %
DECIMALS = 4
#: the toolkit's figure names of the scores block (fractions; -1: undefined)
FIGURES = ("AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large", "AR1", "AR10",
           "AR100", "AR_small", "AR_medium", "AR_large")


def is_2d(rank_by: str | None) -> bool:
    """Whether a split ranked by ``rank_by`` takes COCO uploads (``segm``, ``bbox``)."""
    return rank_by in TASKS


def check_task(task: str, bundle) -> str:
    """``task`` if the bundle can score it, else a U6DError naming the fix."""
    from u6d_bench.datasets.masks import has_coco_gt

    if task not in TASKS:
        raise U6DError(f"unknown 2D task {task!r}", hint="pass --task segm or --task bbox")
    if not has_coco_gt(bundle):
        why = bundle.manifest.get("coco_gt") or "built before 2D ground truth existed"
        raise U6DError(f"--task {task}: the bundle has no 2D ground truth ({why})",
                       path=getattr(bundle, "path", None),
                       hint="rebuild it from a BOP tree with mask_visib/ (u6d-bench build "
                            "bop ROOT --with-masks -o FILE.u6d)")
    return task


def parse_bound(data: bytes, n_images: int) -> str | None:
    """Why ``data`` may not be parsed (None: it may), from counts of its bytes alone.

    ``{``, ``[`` and ``,`` bound the number of Python objects ``json.loads`` makes (a
    string holds a compressed RLE, whose alphabet ``0``..``o`` has ``[`` but neither
    ``{`` nor ``,``: the bound is loose, never short).
    """
    items = data.count(b"{") + data.count(b"[") + data.count(b",") + 1
    need = len(data) + items * BYTES_PER_ITEM
    if need > MAX_PARSE_BYTES:
        return (f"the JSON has up to {items} values: parsing it could take "
                f"{need / 1e9:.1f} GB, more than the server's {MAX_PARSE_BYTES / 1e9:.1f} GB")
    records = data.count(b"{")
    if records > MAX_RECORDS_PER_IMAGE * max(n_images, 1):
        return (f"the JSON has up to {records} records, more than {MAX_RECORDS_PER_IMAGE} "
                f"per image of the split's {n_images} images")
    return None


def records_digest(records: list[dict]) -> str:
    """SHA-256 of the validated records' content in file order: the same detections
    gzipped, re-spaced or with keys in another order are one digest."""
    h = hashlib.sha256(b"u6d-coco-v1")
    for r in records:
        doc = {k: v for k, v in r.items() if not k.startswith("_")}
        h.update(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode("utf-8"))
        h.update(b"\n")
    return h.hexdigest()


def validate_upload(path: Path, bundle, task: str, *, max_problems: int = 200):
    """The checks of ``u6d-eval --coco TASK`` on a spooled upload, as a
    :class:`~u6d_bench.leaderboard.scoring.Validation` (``n_rows``: the records;
    ``line`` of a problem: the record's 1-based position, 0 for the whole file)."""
    from u6d_bench.datasets.masks import load_coco_gt
    from u6d_bench.leaderboard.scoring import Validation, _problem
    from u6d_bench.results.coco_json import read_coco_results

    data = Path(path).read_bytes()  # already gunzipped and bounded by the spool
    gt = load_coco_gt(bundle)
    sizes = gt.image_sizes()
    why = parse_bound(data, len(sizes))
    if why is not None:
        msg = {"line": 0, "column": None, "value": None, "message": why,
               "fix": "keep the top 100 detections per image and object (as BOP scores "
                      "them) and write one flat list of records", "severity": "error"}
        return Validation(ok=False, n_rows=0, errors=[msg], text=f"results.json: {why}")
    rep = read_coco_results(path, task=task, image_sizes=sizes, obj_ids=gt.obj_ids,
                            data=data, max_bytes=len(data))
    try:
        text = rep.format()
    except Exception:  # noqa: BLE001 - the text is a convenience only
        text = ""
    good = rep.records or []
    return Validation(
        ok=rep.ok and bool(good), n_rows=rep.n_records,
        errors=[_problem(p) for p in rep.errors[:max_problems]],
        warnings=[_problem(p) for p in rep.warnings[:max_problems]],
        text=text.replace(str(path), "results.json"),
        rows_sha256=records_digest(good) if rep.ok else "",
    )


def score(path: Path, bundle, task: str, *, ci: bool = True, n_resamples: int = 200,
          seed: int = 0) -> dict:
    """The scores dict of a 2D upload: ``{"coco": <u6d-eval --coco's scores>,
    "mean_time_per_image_s", "counts"}`` (the COCO figures are fractions, as the toolkit
    writes them; ``--ci``'s image and scene intervals of AP, AP50, AP75 included)."""
    from u6d_bench.evaluation.coco import evaluate_coco_file

    _, s = evaluate_coco_file(path, bundle, task, ci=ci, n_resamples=n_resamples, seed=seed)
    t = s.get("bop22_average_time_per_image")
    return {"format": "u6d-coco-scores", "task": task, BLOCK: s,
            "mean_time_per_image_s": t if isinstance(t, int | float) and t >= 0 else -1.0,
            "counts": {"estimates": int(s.get("detections", 0)),
                       "gt": int(s.get("gt_annotations", 0))}}


def headline(scores: dict) -> float | None:
    """The ranked AP of a scores dict, percent (None: not a 2D submission, or undefined:
    pycocotools' -1 where the split has no GT of the task)."""
    from u6d_bench.leaderboard.scoring import _num

    block = scores.get(BLOCK) if isinstance(scores, dict) else None
    v = _num(block.get("AP")) if isinstance(block, dict) else None
    return None if v is None or v < 0 else 100.0 * v


def _round(v):
    from u6d_bench.leaderboard.egress import shown

    return shown(True, v, DECIMALS)


def coarsen(scores: dict) -> dict:
    """The COCO block of a hidden-GT split as it may be shown: the toolkit's figures,
    per-object AP and the intervals rounded to 1e-4 (0.01 %); counts and options kept."""
    b = scores.get(BLOCK) if isinstance(scores, dict) else None
    if not isinstance(b, dict):
        return {}
    out = {k: b[k] for k in ("task", "bbox_type", "detections", "gt_annotations", "images",
                             "records", "records_dropped_invalid",
                             "bop22_average_time_per_image") if k in b}
    out.update({k: _round(b.get(k)) for k in FIGURES if k in b})
    per = b.get("per_object_AP")
    if isinstance(per, dict):
        out["per_object_AP"] = {str(o): _round(v) for o, v in per.items()}
    ci = b.get("confidence_intervals")
    if isinstance(ci, dict):
        out["confidence_intervals"] = {
            str(unit): {str(f): ([_round(x) for x in iv] if isinstance(iv, list) else
                                 iv if f == "method" else None)
                        for f, iv in block.items()}
            for unit, block in ci.items() if isinstance(block, dict)}
    return {BLOCK: out, "task": scores.get("task")}


def interval(scores: dict, *, hidden: bool) -> tuple[float, float] | None:
    """The image-bootstrap 95 % interval of AP, percent (rounded on a hidden split)."""
    from u6d_bench.leaderboard.egress import shown
    from u6d_bench.leaderboard.scoring import _num

    b = scores.get(BLOCK) if isinstance(scores, dict) else None
    ci = b.get("confidence_intervals") if isinstance(b, dict) else None
    img = ci.get("image") if isinstance(ci, dict) else None
    iv = img.get("AP") if isinstance(img, dict) else None
    if not isinstance(iv, list) or len(iv) != 2:
        return None
    lo, hi = _num(iv[0]), _num(iv[1])
    if lo is None or hi is None:
        return None
    return (shown(hidden, 100.0 * lo), shown(hidden, 100.0 * hi))
