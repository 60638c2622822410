"""The 2D stage of a baseline: the image region it took each object to be.

Most pipelines segment before they fit a pose (dbscan-icp's clusters, 3dcor's SPN
segment, sift-ransac's matched keypoints). An estimator that does keeps, per
:meth:`~u6d_bench.baselines.base.Estimator.estimate` call, one :class:`Segment` per
estimate, and returns them from :meth:`~u6d_bench.baselines.base.Estimator.segments`;
``u6d-predict --masks-out masks.json`` writes them as BOP's COCO result records, which
``u6d-eval --coco segm`` scores (docs/baselines.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.files import atomic_writer, require_dir
from u6d_bench.geometry.rle import encode_mask


@dataclass(frozen=True, eq=False)
class Segment:
    """One object's region in one image.

    Attributes
    ----------
    obj_id : int
    score : float
        The estimate's score (higher = more confident).
    mask : (H, W) bool
    """

    obj_id: int
    score: float
    mask: np.ndarray


def mask_of_points(points_m: np.ndarray, K: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The pixels that camera-frame points project to, as an (H, W) bool mask.

    Points back-projected from a depth image land on their own pixel again (the
    projection is rounded to the nearest pixel centre); points behind the camera or
    outside the image are left out.
    """
    p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    h, w = int(shape[0]), int(shape[1])
    out = np.zeros((h, w), dtype=bool)
    front = p[:, 2] > 0
    if not front.any():
        return out
    q = p[front] @ np.asarray(K, dtype=np.float64).T
    u = np.rint(q[:, 0] / q[:, 2]).astype(np.int64)
    v = np.rint(q[:, 1] / q[:, 2]).astype(np.int64)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out[v[ok], u[ok]] = True
    return out


def coco_records(scene_id: int, im_id: int, segments: list[Segment], time_s: float
                 ) -> list[dict]:
    """BOP COCO result records of one image's segments (compressed RLE, the mask's box)."""
    out = []
    for s in segments:
        m = np.asarray(s.mask, dtype=bool)
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        if len(rows) == 0:
            continue  # an empty region is no detection
        box = [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1),
               int(rows[-1] - rows[0] + 1)]
        out.append({"scene_id": int(scene_id), "image_id": int(im_id),
                    "category_id": int(s.obj_id), "score": float(s.score), "bbox": box,
                    "segmentation": encode_mask(m), "time": float(time_s)})
    return out


PARTIAL_SUFFIX = ".partial"


def _partial(path: Path) -> Path:
    return path.with_name(path.name + PARTIAL_SUFFIX)


def _read_partial(path: Path) -> dict[tuple[int, int], list[dict]]:
    out: dict[tuple[int, int], list[dict]] = {}
    p = _partial(path)
    if not p.is_file():
        return out
    with open(p, encoding="utf-8") as f:
        for line in f:
            try:
                doc = json.loads(line)
                out[(int(doc["image"][0]), int(doc["image"][1]))] = list(doc["records"])
            except (ValueError, KeyError, TypeError, IndexError):
                break  # a line cut by an interruption: that image is redone
    return out


def open_partial(path: Path, done: set, *, overwrite: bool):
    """The per-image log of a ``--masks-out`` run, opened for appending.

    A resumed run must find the masks of every image it skips; if it does not (the
    first run had no ``--masks-out``), it is refused before any work.
    """
    p = _partial(path)
    require_dir(path.parent, hint="create it")
    if overwrite and p.exists():
        p.unlink()
    have = _read_partial(path)
    missing = sorted(done - set(have))
    if missing:
        raise U6DError(
            f"{len(missing)} images of the result file being resumed have no masks in "
            f"{p} (e.g. scene {missing[0][0]} image {missing[0][1]})",
            hint="rerun with --overwrite to redo every image with --masks-out.")
    f = open(p, "w", encoding="utf-8")  # rewritten with the complete lines only
    for key, recs in sorted(have.items()):
        f.write(json.dumps({"image": list(key), "records": recs}) + "\n")
    f.flush()
    return f


def finish_partial(path: Path, keys: set) -> int:
    """Write the COCO result JSON from the log (images of ``keys``, in image order);
    returns the number of records.

    The log stays beside the JSON, as the CSV's progress file does: a later run with
    more images (a larger ``--limit``) resumes from it.
    """
    have = _read_partial(path)
    recs = [r for key in sorted(k for k in have if k in keys) for r in have[key]]
    with atomic_writer(path, perm=0o644) as f:
        f.write(json.dumps(recs).encode("utf-8"))
    return len(recs)
