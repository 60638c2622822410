"""BOP's COCO result files (2D detection / segmentation): read and validate.

The format of ``scripts/eval_bop22_coco.py`` (the BOP toolkit): one JSON list (``.json``
or ``.json.gz``) of records ``{"scene_id", "image_id", "category_id" (the object id),
"score", "bbox": [x, y, w, h] (pixels), "segmentation": {"counts", "size": [h, w]}
(COCO RLE, compressed string or uncompressed list), "time" (seconds for the image, the
same on every record of that image; -1 unknown)}``.

Every finding is a :class:`~u6d_bench.results.problems.Problem` whose ``line`` is the
record's 1-based position in the list (``record 7``), with the field and the fix, as the
CSV validator reports lines. The file is parsed with bounds: at most ``max_bytes`` of
(decompressed) text, and a nesting deeper than JSON's own recursion guard allows is a
located error, never a crash. Each RLE must cover exactly its image (decoded at once for
every mask, :func:`u6d_bench.geometry.rle.decode_strings`), and its text may not be
longer than a mask of that size can need.

The checks go beyond the toolkit's ``inout.check_coco_results`` (which checks keys and
types only): unknown images and categories, the wrong id scheme, a mask of another
image's size, a box outside its image, a malformed RLE are all errors here.
"""

from __future__ import annotations

import gzip
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.rle import MAX_GROUPS, check_counts, counts_to_string, decode_strings
from u6d_bench.results.problems import ERROR, WARNING, Problem, format_findings, shorten

TASKS = ("segm", "bbox")
#: default bound on the (decompressed) text of a COCO result file
DEFAULT_MAX_BYTES = 4 * 1024**3
#: the toolkit's tolerance between the times of one image's records (s)
TIME_TOLERANCE_S = 0.001
_REQUIRED = ("scene_id", "image_id", "category_id", "score")
_RENAMES = {"im_id": "image_id", "obj_id": "category_id"}


@dataclass(eq=False)
class CocoReport:
    """What :func:`read_coco_results` found.

    Attributes
    ----------
    path : Path
    task : str
        ``segm`` or ``bbox``.
    errors, warnings : list[Problem]
        ``line`` = the record's 1-based position in the list (0 for the whole file).
    records : list[dict] or None
        The records without errors, normalised (compressed RLE strings; ``bbox``,
        ``segmentation``, ``time`` only where given), each with ``_record`` (its
        position); None where the file could not be read at all.
    n_records : int
    fatal : bool
        An error concerns the whole file.
    """

    path: Path
    task: str
    errors: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)
    records: list | None = None
    n_records: int = 0
    fatal: bool = False

    @property
    def ok(self) -> bool:
        return not self.errors

    def add(self, record: int, column: str, value, message: str, fix: str = "",
            kind: str = "", severity: str = ERROR) -> None:
        p = Problem(record, column, shorten(value) if value != "" else "", message, fix,
                    severity, kind)
        (self.errors if severity == ERROR else self.warnings).append(p)

    def format(self, max_per_kind: int | None = 20) -> str:
        """Every finding (``PATH: record N: error [field]: ...``), then a summary."""
        out = format_findings(
            self.errors + self.warnings,
            lambda p: p.format(where=f"{self.path}: record {p.line}" if p.line
                               else str(self.path)),
            max_per_kind)
        out.append(self.summary())
        return "\n".join(out)

    def summary(self) -> str:
        bad = len({p.line for p in self.errors})
        state = "OK" if self.ok else "INVALID"
        text = (f"{self.path}: {state}: {self.n_records} records, {len(self.errors)} errors "
                f"on {bad} records, {len(self.warnings)} warnings")
        if self.records is not None:
            text += f"; {len(self.records)} valid records"
        return text

    def to_dict(self) -> dict:
        return {"path": str(self.path), "task": self.task, "ok": self.ok,
                "records": self.n_records, "fatal": self.fatal,
                "valid_records": None if self.records is None else len(self.records),
                "errors": [p.to_dict() for p in self.errors],
                "warnings": [p.to_dict() for p in self.warnings]}


_READ_CHUNK = 16 * 1024**2


def read_text_bounded(path: Path, max_bytes: int) -> bytes:
    """The file's bytes (gunzipped where it is gzip), refusing more than ``max_bytes``."""
    try:
        with open(path, "rb") as f:
            magic = f.read(2)
            f.seek(0)
            stream = gzip.GzipFile(fileobj=f) if magic == b"\x1f\x8b" else f
            # in chunks: read(max_bytes + 1) asks for the whole bound at once (4 GiB by
            # default), which fails under a memory limit whatever the file's size
            parts, n = [], 0
            while n <= max_bytes:
                chunk = stream.read(min(_READ_CHUNK, max_bytes + 1 - n))
                if not chunk:
                    break
                parts.append(chunk)
                n += len(chunk)
            data = b"".join(parts)
    except FileNotFoundError:
        raise U6DError("result file not found", path=path) from None
    except (OSError, EOFError, zlib.error) as e:
        raise U6DError(f"cannot read the result file ({e})", path=path,
                       hint="the gzip stream is damaged or truncated: write it again.") from None
    if len(data) > max_bytes:
        raise U6DError(f"the result file holds more than {max_bytes} bytes of JSON",
                       path=path, hint="split it or raise the limit.")
    return data


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(float(v)))


def read_coco_results(path, *, task: str, image_sizes: dict, obj_ids,
                      max_bytes: int = DEFAULT_MAX_BYTES, data: bytes | None = None
                      ) -> CocoReport:
    """Read and validate a BOP COCO result file against a split.

    Parameters
    ----------
    path : str or Path
        ``.json`` or ``.json.gz`` (gzip is recognised by its content).
    task : str
        ``segm`` (every record needs a segmentation) or ``bbox`` (every record a box).
    image_sizes : dict
        ``(scene_id, im_id) -> (height, width)`` of every image of the split.
    obj_ids : iterable of int
        The dataset's objects (the valid ``category_id``).
    max_bytes : int
        Refuse a file whose JSON text is larger.
    data : bytes, optional
        The file's content, already read (the leaderboard's upload).

    Returns
    -------
    CocoReport
    """
    if task not in TASKS:
        raise U6DError(f"unknown COCO task {task!r}", hint="use segm or bbox.")
    path = Path(path)
    rep = CocoReport(path=path, task=task)
    if data is None:
        data = read_text_bounded(path, max_bytes)
    elif len(data) > max_bytes:
        rep.fatal = True
        rep.add(0, "", "", f"the file holds more than {max_bytes} bytes of JSON",
                "split it", "too-large")
        return rep
    try:
        doc = json.loads(data)
    except json.JSONDecodeError as e:
        rep.fatal = True
        rep.add(0, "", "", f"not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}",
                "write the file with json.dump", "json")
        return rep
    except RecursionError:
        rep.fatal = True
        rep.add(0, "", "", "the JSON is nested too deeply (a COCO result file has 4 levels)",
                "write a flat list of records", "json")
        return rep
    except (UnicodeDecodeError, ValueError) as e:
        rep.fatal = True
        rep.add(0, "", "", f"not JSON text ({e})", "write UTF-8 JSON", "json")
        return rep
    if not isinstance(doc, list):
        rep.fatal = True
        rep.add(0, "", type(doc).__name__, "the file must hold a JSON list of records",
                "write [ {...}, {...} ] (BOP's save_coco_results)", "not-a-list")
        return rep
    rep.n_records = len(doc)
    if not doc:
        rep.fatal = True
        rep.add(0, "", "", "the file holds no records", "write at least one record", "empty")
        return rep
    obj_ids = {int(o) for o in obj_ids}
    known = set(image_sizes)
    good: list[dict] = []
    unknown_image: list[tuple[int, int, int]] = []
    pending: list[tuple[dict, int, int, int]] = []  # compressed RLEs to decode at once
    for n, r in enumerate(doc, start=1):
        rec = _check_record(rep, n, r, task, image_sizes, obj_ids, known, unknown_image)
        if rec is None:
            continue
        seg = rec.get("segmentation")
        if isinstance(seg, dict) and isinstance(seg["counts"], str):
            h, w = seg["size"]
            pending.append((rec, n, h, w))
        good.append(rec)
    bad_rle = _check_compressed(rep, pending)
    good = [r for r in good if r["_record"] not in bad_rle]
    _check_id_scheme(rep, unknown_image, known)
    _check_boxes_given(rep, good, task)
    _check_times(rep, good)
    bad = {p.line for p in rep.errors}
    rep.records = [r for r in good if r["_record"] not in bad]
    return rep


def _check_record(rep, n, r, task, sizes, obj_ids, known, unknown_image) -> dict | None:
    if not isinstance(r, dict):
        rep.add(n, "", type(r).__name__, "a record must be a JSON object",
                "write {\"scene_id\": ..., \"image_id\": ..., ...}", "record")
        return None
    ok = True
    for key in _REQUIRED:
        if key not in r:
            old = next((o for o, new in _RENAMES.items() if new == key and o in r), None)
            fix = (f"rename {old} to {key} (BOP's COCO results use {key})" if old
                   else f"add {key}")
            rep.add(n, key, "", f"'{key}' is missing", fix, "missing")
            ok = False
    if not ok:
        return None
    for key in ("scene_id", "image_id", "category_id"):
        if not _is_int(r[key]):
            rep.add(n, key, repr(r[key]), f"'{key}' must be an integer", "write it as 7, not "
                    "7.0 or \"7\"", "type")
            ok = False
    if not _is_num(r["score"]):
        rep.add(n, "score", repr(r["score"]), "'score' must be a finite number",
                "write the detector's confidence", "type")
        ok = False
    if "time" in r and not _is_num(r["time"]):
        rep.add(n, "time", repr(r["time"]), "'time' must be a finite number (seconds; -1 "
                "unknown)", "write the image's run time or -1", "type")
        ok = False
    if not ok:
        return None
    image = (r["scene_id"], r["image_id"])
    if image not in known:
        unknown_image.append((n, *image))
        rep.add(n, "image_id", f"scene {image[0]} image {image[1]}",
                "no such image in the split", "use the BOP ids: scene_id = the scene folder "
                "number, image_id = the image number in it (scene_gt.json's keys)",
                "unknown-image")
        return None
    if r["category_id"] not in obj_ids:
        rep.add(n, "category_id", r["category_id"], "unknown category (not an object id of "
                "the dataset)", f"category_id is the BOP object id, one of "
                f"{shorten(str(sorted(obj_ids)), 80)}", "unknown-category")
        return None
    h, w = sizes[image]
    rec = {"scene_id": r["scene_id"], "image_id": r["image_id"],
           "category_id": r["category_id"], "score": r["score"], "_record": n}
    if "time" in r:
        rec["time"] = r["time"]
    if task == "bbox" or "bbox" in r:
        box = _check_box(rep, n, r.get("bbox"), h, w, required=task == "bbox")
        if box is False:
            return None
        if box is not None:
            rec["bbox"] = box
    if task == "segm":
        seg = _check_segmentation(rep, n, r.get("segmentation"), h, w)
        if seg is None:
            return None
        rec["segmentation"] = seg
    return rec


def _check_box(rep, n, box, h, w, required):
    if box is None:
        if required:
            rep.add(n, "bbox", "", "'bbox' is missing (task bbox)", "add [x, y, w, h] in "
                    "pixels", "missing")
            return False
        return None
    if (not isinstance(box, list) or len(box) != 4 or not all(_is_num(v) for v in box)):
        rep.add(n, "bbox", repr(box), "'bbox' must be 4 finite numbers [x, y, w, h]",
                "write the box as [x, y, width, height] in pixels", "bbox")
        return False
    x, y, bw, bh = (float(v) for v in box)
    if bw < 0 or bh < 0:
        rep.add(n, "bbox", repr(box), "negative box width or height", "write [x, y, width, "
                "height], not [x1, y1, x2, y2] in the wrong order", "bbox")
        return False
    if x >= w or y >= h or x + bw <= 0 or y + bh <= 0:
        rep.add(n, "bbox", repr(box), f"the box lies outside the {w} x {h} image",
                "boxes are [x, y, width, height] in pixels of this image (not normalised, "
                "not [x1, y1, x2, y2])", "bbox-outside")
        return False
    if x < 0 or y < 0 or x + bw > w or y + bh > h:
        rep.add(n, "bbox", repr(box), f"the box extends past the {w} x {h} image (scored as "
                "given)", "clip it to the image if that is not meant", "bbox-border", WARNING)
    return list(box)


def _check_segmentation(rep, n, seg, h, w):
    if seg is None:
        rep.add(n, "segmentation", "", "'segmentation' is missing (task segm)",
                "add the mask as COCO RLE: pycocotools.mask.encode, counts decoded to str",
                "missing")
        return None
    if not isinstance(seg, dict) or "counts" not in seg or "size" not in seg:
        rep.add(n, "segmentation", type(seg).__name__, "'segmentation' must be a COCO RLE "
                "{\"counts\", \"size\"} (polygons are not BOP's format)",
                "encode the mask with pycocotools.mask.encode", "rle")
        return None
    size: list = seg["size"]
    if not (isinstance(size, list) and len(size) == 2 and all(_is_int(v) for v in size)):
        rep.add(n, "segmentation.size", repr(size), "'size' must be [height, width]",
                "write [h, w] of the image", "rle")
        return None
    if size != [h, w]:
        rep.add(n, "segmentation.size", repr(size), f"the mask is {size[0]} x {size[1]} "
                f"(h x w) but its image is {h} x {w}", "encode a mask of the image's size "
                "(a transposed mask gives [w, h])", "rle-size")
        return None
    counts = seg["counts"]
    if isinstance(counts, str):
        if len(counts) > MAX_GROUPS * (h * w + 1):
            rep.add(n, "segmentation.counts", f"{len(counts)} characters", "the RLE is longer "
                    "than any mask of this size needs", "encode the mask with "
                    "pycocotools.mask.encode", "rle")
            return None
        if not counts.isascii():
            rep.add(n, "segmentation.counts", shorten(counts), "not a COCO RLE string",
                    "encode the mask with pycocotools.mask.encode", "rle")
            return None
        return {"counts": counts, "size": [h, w]}
    if isinstance(counts, list):
        if len(counts) > h * w + 1 or not all(_is_int(v) for v in counts):
            rep.add(n, "segmentation.counts", f"{len(counts)} values", "uncompressed RLE "
                    "counts must be at most h x w + 1 integers", "encode the mask again",
                    "rle")
            return None
        c = np.asarray(counts, np.int64)
        state = check_counts(c, np.array([0, len(c)]), np.array([[h, w]]))[0]
        if state:
            what = ("a count is negative" if state == 1 else
                    f"the counts sum to {int(c.sum())}, not h x w = {h * w}")
            rep.add(n, "segmentation.counts", shorten(str(counts)), f"malformed RLE: {what}",
                    "encode the mask of this image again", "rle")
            return None
        rep.add(n, "segmentation.counts", "", "uncompressed RLE, compressed for scoring "
                "(the toolkit's eval crashes on these when a bbox is also given)",
                "write counts with pycocotools.mask.encode", "rle-uncompressed", WARNING)
        return {"counts": counts_to_string(c), "size": [h, w]}
    rep.add(n, "segmentation.counts", type(counts).__name__, "'counts' must be a string "
            "(compressed RLE) or a list of integers", "encode the mask with "
            "pycocotools.mask.encode", "rle")
    return None


def _check_compressed(rep, pending) -> set[int]:
    """Decode every compressed RLE at once; returns the records with a bad one."""
    if not pending:
        return set()
    counts, offsets, bad = decode_strings([p[0]["segmentation"]["counts"].encode("ascii")
                                          for p in pending])
    sizes = np.array([[p[2], p[3]] for p in pending], np.int64)
    state = check_counts(counts, offsets, sizes)
    out = set()
    for j in np.flatnonzero(bad | (state > 0)).tolist():
        rec, n, h, w = pending[j]
        if bad[j]:
            what = "not a valid compressed RLE string (a character or a value is cut off)"
        elif state[j] == 1:
            what = "a run length is negative or too large"
        else:
            total = int(counts[offsets[j]:offsets[j + 1]].sum())
            what = f"the runs cover {total} pixels, not h x w = {h * w}"
        rep.add(n, "segmentation.counts", rec["segmentation"]["counts"],
                f"malformed RLE: {what}", "encode the mask of this image with "
                "pycocotools.mask.encode", "rle")
        out.add(n)
    return out


def _check_id_scheme(rep, unknown, known) -> None:
    """Where most records name unknown images, say which id scheme they look like."""
    if not unknown or len(unknown) < max(3, rep.n_records // 2):
        return
    pairs = [(s, i) for _, s, i in unknown]
    tests = {
        "scene_id and image_id are swapped": [(i, s) for s, i in pairs],
        "image ids are 1-based where the dataset's start at 0 (subtract 1)":
            [(s, i - 1) for s, i in pairs],
        "image ids are 0-based where the dataset's start at 1 (add 1)":
            [(s, i + 1) for s, i in pairs],
    }
    for what, cand in tests.items():
        hit = sum(c in known for c in cand)
        if hit >= 0.9 * len(cand):
            rep.add(unknown[0][0], "image_id", "", f"{len(unknown)} records name images the "
                    f"split lacks, and the ids look wrong: {what}", "write the BOP ids of "
                    "scene_gt.json", "id-scheme")
            return
    rep.add(unknown[0][0], "image_id", "", f"{len(unknown)} of {rep.n_records} records name "
            "images the split lacks: the file is for another split or uses another id "
            "scheme (e.g. merged COCO image ids)", "score it against its own split; "
            "image_id is the image number within its scene", "id-scheme")


def _check_boxes_given(rep, good, task) -> None:
    """segm: pycocotools takes its areas from the boxes when the first record has one, so
    every record or none must give one (the toolkit crashes or mixes areas otherwise)."""
    if task != "segm" or not good:
        return
    with_box = [r for r in good if "bbox" in r]
    if with_box and len(with_box) < len(good):
        first = next(r for r in good if "bbox" not in r) if "bbox" in good[0] else with_box[0]
        rep.add(first["_record"], "bbox", "", f"{len(with_box)} of {len(good)} records give a "
                "bbox: pycocotools takes every detection's area from its box when the first "
                "record has one", "give a bbox on every record or on none", "bbox-mixed")


def _check_times(rep, good) -> None:
    first: dict[tuple[int, int], float] = {}
    for r in good:
        t = r.get("time")
        if t is None or t < 0:
            continue
        key = (r["scene_id"], r["image_id"])
        if key in first and abs(first[key] - t) > TIME_TOLERANCE_S:
            rep.add(r["_record"], "time", repr(t), f"the time of scene {key[0]} image "
                    f"{key[1]} differs from its first record's ({first[key]!r})",
                    "write the image's run time on every record of the image", "time")
        first.setdefault(key, t)
