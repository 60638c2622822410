"""The 2D ground truth of a bundle: visible masks (RLE) and boxes of its GT instances.

BOP scores 2D detection and segmentation (``scripts/eval_bop22_coco.py``) against per
scene COCO files that ``scripts/calc_gt_coco.py`` makes from a tree; this module makes
the same annotations, once, at build time, so that ``u6d-eval --coco`` needs only the
bundle. Per GT instance of every evaluated image (every object, ``scene_gt.json`` order,
as the toolkit):

- the visible mask (``mask_visib/IMAGE_INSTANCE.png``) as uncompressed COCO counts, and
  its pixel count (``area``);
- the modal box (of the visible mask) and the amodal box (of the full mask,
  ``mask/IMAGE_INSTANCE.png``), ``[x, y, w, h]`` in pixels;
- ``ignore`` = ``visib_fract < 0.1`` (``scene_gt_info.json``);
- whether each box kind keeps it: the toolkit leaves out an instance whose visible mask is
  empty, and, for the amodal files, one whose full mask is empty.

Where a tree ships ``scene_gt_coco.json`` (and ``scene_gt_coco_modal.json``) but no mask
images, the annotations are read from those files instead. The synthetic generator
(``u6d-bench synth``) writes ``mask/`` and ``mask_visib/`` like any BOP tree.

Stored in the bundle under ``coco/`` (read lazily, when ``--coco`` asks for them; their
sha256 is checked then like every member's).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.rle import decode_strings, mask_counts

PREFIX = "coco/"
#: BOP's threshold: an instance less visible than this is flagged ``ignore``
VISIB_IGNORE_BELOW = 0.1
_ANN = ("scene_id", "im_id", "obj_id", "gt_id", "area", "bbox_modal", "bbox_amodal",
        "ignore", "modal", "amodal", "offsets")
_IMG = ("scene_id", "im_id", "width", "height")
_EVAL = ("scene_id", "im_id")


@dataclass(frozen=True, eq=False)
class CocoGT:
    """The 2D annotations of a split (columns; :mod:`module docstring <.masks>`).

    Attributes
    ----------
    ann : dict[str, ndarray]
        Per instance: scene_id, im_id, obj_id, gt_id (index in scene_gt.json; -1 when read
        from a scene_gt_coco.json), area (visible pixels), bbox_modal, bbox_amodal (A, 4)
        int, ignore, modal, amodal (bool: kept in the modal / amodal annotations),
        offsets (A + 1,): instance ``k``'s counts are ``counts[offsets[k]:offsets[k + 1]]``.
    counts : (C,) uint32
        The uncompressed COCO counts of every visible mask, concatenated.
    images : dict[str, ndarray]
        scene_id, im_id, width, height of every annotated image.
    evaluated : dict[str, ndarray]
        scene_id, im_id of the images the toolkit evaluates (those of
        ``test_targets_bop19.json``, in the order of their first entry there).
    obj_ids : list[int]
        The dataset's objects (the COCO categories).
    source : str
        Where the annotations came from.
    """

    ann: dict
    counts: np.ndarray
    images: dict
    evaluated: dict
    obj_ids: list
    source: str

    def segmentation(self, k: int) -> dict:
        """Instance ``k``'s visible mask as an uncompressed RLE (the toolkit's form)."""
        o = self.ann["offsets"]
        i = self._image_index(int(self.ann["scene_id"][k]), int(self.ann["im_id"][k]))
        h, w = int(self.images["height"][i]), int(self.images["width"][i])
        return {"counts": self.counts[o[k]:o[k + 1]].tolist(), "size": [h, w]}

    def _image_index(self, scene_id: int, im_id: int) -> int:
        if not hasattr(self, "_index"):
            object.__setattr__(self, "_index", {
                (int(s), int(i)): n for n, (s, i) in
                enumerate(zip(self.images["scene_id"].tolist(), self.images["im_id"].tolist()))})
        return self._index[(scene_id, im_id)]

    def image_sizes(self) -> dict[tuple[int, int], tuple[int, int]]:
        """(scene_id, im_id) -> (height, width) of every annotated image."""
        im = self.images
        return {(int(s), int(i)): (int(h), int(w)) for s, i, w, h in
                zip(im["scene_id"].tolist(), im["im_id"].tolist(), im["width"].tolist(),
                    im["height"].tolist())}


def bbox_of_mask(mask: np.ndarray) -> list[int]:
    """``[x, y, w, h]`` of a boolean mask's set pixels (the toolkit's
    ``bbox_from_binary_mask``); ``[-1, -1, -1, -1]`` when empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return [-1, -1, -1, -1]
    return [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)]


def _read_png_mask(path: Path) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            a = np.asarray(im)
    except FileNotFoundError:
        raise U6DError("mask image not found", path=path,
                       hint="extract the dataset's mask and mask_visib folders.") from None
    except Exception as e:  # PIL raises OSError, SyntaxError, ValueError on broken files
        raise U6DError(f"cannot read mask image ({type(e).__name__}: {e})", path=path,
                       hint="the file is corrupt or truncated: re-extract it.") from None
    return (a > 0) if a.ndim == 2 else (a > 0).any(axis=2)


def _evaluated_images(tables) -> dict:
    """Images of the toolkit's default targets file, in the order of their first entry."""
    t = tables.targets19
    keys = np.stack([t["scene_id"], t["im_id"]], 1).astype(np.int64).reshape(-1, 2)
    _, first = np.unique(keys, axis=0, return_index=True)
    keys = keys[np.sort(first)]
    return {"scene_id": keys[:, 0].copy(), "im_id": keys[:, 1].copy()}


def read_coco_gt(ds, tables) -> CocoGT:
    """The 2D annotations of a BOP split (module docstring).

    Parameters
    ----------
    ds : BopDataset
    tables : BopTables
        The split's raw tables (:func:`~u6d_bench.datasets.bop_tables.read_bop_tables`):
        which images, every instance with its ``gt_id`` and ``visib_fract``.

    Raises
    ------
    U6DError
        No masks and no scene_gt_coco.json; a visibility missing; an unreadable mask.
    """
    g = tables.gt
    im = tables.images
    cols: dict[str, list] = {k: [] for k in _ANN if k != "offsets"}
    chunks: list[np.ndarray] = []
    sizes: dict[tuple[int, int], tuple[int, int]] = {}
    sources = set()
    by_image: dict[tuple[int, int], list[int]] = {}
    for j, key in enumerate(zip(g["scene_id"].tolist(), g["im_id"].tolist())):
        by_image.setdefault(key, []).append(j)
    cam_size = {}
    for s, i in zip(im["scene_id"].tolist(), im["im_id"].tolist()):
        sdir = ds.scene_dir(s)
        if s not in cam_size:
            cam, _ = ds._camera_file(s)
            cam_size[s] = ((int(cam["height"]), int(cam["width"]))
                           if cam and "width" in cam and "height" in cam else None)
        rows = by_image.get((s, i), [])
        if (sdir / "mask_visib").is_dir():
            sources.add("mask_visib/ and mask/ images, scene_gt_info.json")
            for j in rows:
                k = int(g["gt_id"][j])
                vf = float(g["visib_fract"][j])
                if not np.isfinite(vf):
                    raise U6DError(
                        f"image {i}, instance {k}: no visib_fract, needed for BOP's ignore "
                        "flag", path=sdir / "scene_gt_info.json",
                        hint="copy the dataset's scene_gt_info.json files and rebuild.")
                vis = _read_png_mask(sdir / "mask_visib" / f"{i:06d}_{k:06d}.png")
                full_p = sdir / "mask" / f"{i:06d}_{k:06d}.png"
                full = _read_png_mask(full_p) if full_p.is_file() else None
                sizes.setdefault((s, i), vis.shape)
                if vis.shape != sizes[(s, i)]:
                    raise U6DError(f"mask of size {vis.shape} in an image of size "
                                   f"{sizes[(s, i)]}", path=sdir / "mask_visib")
                area = int(vis.sum())
                cols["scene_id"].append(s)
                cols["im_id"].append(i)
                cols["obj_id"].append(int(g["obj_id"][j]))
                cols["gt_id"].append(k)
                cols["area"].append(area)
                cols["bbox_modal"].append(bbox_of_mask(vis))
                cols["bbox_amodal"].append(bbox_of_mask(full) if full is not None
                                           else [-1, -1, -1, -1])
                cols["ignore"].append(vf < VISIB_IGNORE_BELOW)
                cols["modal"].append(area > 0)
                cols["amodal"].append(area > 0 and full is not None and bool(full.any()))
                chunks.append(mask_counts(vis))
        elif (sdir / "scene_gt_coco.json").is_file():
            sources.add("scene_gt_coco.json")
            _from_coco_files(sdir, s, i, cols, chunks, sizes)
        else:
            raise U6DError(
                "no mask_visib/ folder and no scene_gt_coco.json: the 2D ground truth "
                "cannot be made", path=sdir,
                hint="extract the dataset's mask_visib and mask folders (or its "
                "scene_gt_coco.json files), or build with --no-masks.")
        if (s, i) not in sizes:
            if cam_size[s] is None:
                raise U6DError(f"image {i}: no masks and no image size in camera.json",
                               path=sdir, hint="add the dataset's camera.json.")
            sizes[(s, i)] = cam_size[s]
    A = len(cols["obj_id"])
    ann = {k: np.asarray(v, dtype=bool if k in ("ignore", "modal", "amodal") else np.int64)
           for k, v in cols.items()}
    for k in ("bbox_modal", "bbox_amodal"):
        ann[k] = ann[k].reshape(A, 4)
    lens = np.array([len(c) for c in chunks], np.int64)
    ann["offsets"] = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    counts = (np.concatenate(chunks) if chunks else np.zeros(0)).astype(np.uint32)
    keys = sorted(sizes)
    images = {"scene_id": np.array([k[0] for k in keys], np.int64),
              "im_id": np.array([k[1] for k in keys], np.int64),
              "height": np.array([sizes[k][0] for k in keys], np.int64),
              "width": np.array([sizes[k][1] for k in keys], np.int64)}
    return CocoGT(ann=ann, counts=counts, images=images, evaluated=_evaluated_images(tables),
                  obj_ids=sorted(int(o) for o in tables.models_info), source="; ".join(
                      sorted(sources)))


def _coco_doc(path: Path) -> dict:
    from u6d_bench.datasets._io import read_json

    doc = read_json(path, path.name)
    if not isinstance(doc, dict) or not isinstance(doc.get("annotations"), list):
        raise U6DError("not a COCO annotation file (no annotations list)", path=path)
    return doc


def _from_coco_files(sdir: Path, s: int, i: int, cols, chunks, sizes) -> None:
    """Append image ``i``'s annotations from a shipped scene_gt_coco.json (the amodal
    ones) and, where shipped, scene_gt_coco_modal.json (the modal ones, which may hold
    instances the amodal file leaves out): each file's annotations are rows of their own
    box kind. Without a modal file, the modal boxes are those of the visible masks."""
    cache = _from_coco_files.__dict__.setdefault("cache", {})
    path = sdir / "scene_gt_coco.json"
    if path not in cache:
        cache.clear()
        modal_p = sdir / "scene_gt_coco_modal.json"
        cache[path] = (_coco_doc(path), _coco_doc(modal_p) if modal_p.is_file() else None)
    doc, modal = cache[path]
    img = next((x for x in doc.get("images", []) if x.get("id") == i), None)
    if img is not None:
        sizes[(s, i)] = (int(img["height"]), int(img["width"]))
    files = [(path, doc, "amodal" if modal is not None else "both")]
    if modal is not None:
        files.append((sdir / "scene_gt_coco_modal.json", modal, "modal"))
    for where, d, kind in files:
        anns = [a for a in d["annotations"] if a.get("image_id") == i]
        for n, a in enumerate(anns):
            try:
                seg = a["segmentation"]
                h, w = (int(v) for v in seg["size"])
                if isinstance(seg["counts"], str):
                    c, _, bad = decode_strings([seg["counts"].encode("ascii")])
                    if bad[0]:
                        raise ValueError("malformed compressed RLE")
                else:
                    c = np.asarray(seg["counts"], np.int64)
                if c.sum() != h * w or (c < 0).any():
                    raise ValueError("RLE does not cover the image")
                edges = np.cumsum(c)
                vis = np.zeros(h * w, bool)
                for a0, a1 in zip(edges[0::2], edges[1::2]):
                    vis[a0:a1] = True
                vis = vis.reshape((h, w), order="F")
                box = [int(v) for v in a["bbox"]]
                cols["scene_id"].append(s)
                cols["im_id"].append(i)
                cols["obj_id"].append(int(a["category_id"]))
                cols["gt_id"].append(-1)
                cols["area"].append(int(a["area"]))
                cols["bbox_modal"].append(box if kind == "modal" else bbox_of_mask(vis))
                cols["bbox_amodal"].append(box if kind != "modal" else [-1, -1, -1, -1])
                cols["ignore"].append(bool(a.get("ignore", False)))
                cols["modal"].append(kind != "amodal")
                cols["amodal"].append(kind != "modal")
                chunks.append(c)
                sizes.setdefault((s, i), (h, w))
            except (KeyError, TypeError, ValueError, UnicodeEncodeError) as e:
                raise U6DError(f"image {i}, annotation {n}: malformed ({e})", path=where,
                               hint="re-extract the dataset's scene_gt_coco files.") from None


# ---------------------------------------------------------------------- bundle members
def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), version=(1, 0), allow_pickle=False)
    return buf.getvalue()


def coco_members(gt: CocoGT) -> dict[str, bytes]:
    """``coco/...`` bundle members (deterministic bytes)."""
    out = {f"{PREFIX}counts.npy": _npy(gt.counts)}
    for group, names in (("ann", _ANN), ("images", _IMG), ("evaluated", _EVAL)):
        for c in names:
            out[f"{PREFIX}{group}/{c}.npy"] = _npy(getattr(gt, group)[c])
    out[f"{PREFIX}info.json"] = (json.dumps({"obj_ids": list(gt.obj_ids), "source": gt.source,
                                             "ignore_below_visib_fract": VISIB_IGNORE_BELOW},
                                            sort_keys=True, indent=1) + "\n").encode()
    return out


def has_coco_gt(bundle) -> bool:
    """Whether a bundle holds the 2D ground truth."""
    return f"{PREFIX}info.json" in bundle.manifest.members


def load_coco_gt(bundle) -> CocoGT:
    """The 2D ground truth of a loaded bundle, read (and checksum-verified) from its file.

    Raises
    ------
    U6DError
        The bundle has none (naming why and how to rebuild), or a member is damaged.
    """
    from u6d_bench.datasets.bundle import _load_npy
    from u6d_bench.datasets.bundle_format import _sha256_bytes
    from u6d_bench.datasets.bundle_verify import _open_zip, _read_member

    listed = bundle.manifest.members
    if not has_coco_gt(bundle):
        why = bundle.manifest.get("coco_gt") or "built before 2D ground truth existed"
        raise U6DError(
            f"this bundle has no 2D ground truth (masks, boxes): {why}",
            path=bundle.path,
            hint="rebuild it from a BOP tree with mask_visib/ and mask/ (or "
            "scene_gt_coco.json files): u6d-bench build bop ROOT -o FILE.u6d.")
    path = Path(bundle.path)
    data = {}
    with _open_zip(path) as zf:
        for name in sorted(n for n in listed if n.startswith(PREFIX)):
            blob = _read_member(zf, name, path)
            if _sha256_bytes(blob) != listed[name]:
                raise U6DError(f"checksum of bundle member {name} does not match the manifest",
                               path=path, hint="the bundle is corrupt: rebuild or copy it again.")
            data[name] = blob
    try:
        info = json.loads(data[f"{PREFIX}info.json"].decode("utf-8"))
        groups = {g: {c: _load_npy(data[f"{PREFIX}{g}/{c}.npy"], c, path) for c in names}
                  for g, names in (("ann", _ANN), ("images", _IMG), ("evaluated", _EVAL))}
        return CocoGT(counts=_load_npy(data[f"{PREFIX}counts.npy"], "counts", path),
                      obj_ids=[int(o) for o in info["obj_ids"]], source=str(info["source"]),
                      **groups)
    except (KeyError, TypeError, ValueError, UnicodeDecodeError, zipfile.BadZipFile) as e:
        raise U6DError(f"bundle members {PREFIX}... are malformed ({e})", path=path,
                       hint="rebuild the bundle.") from None


def coco_gt_or_reason(dataset, tables, *, required: bool = False
                      ) -> tuple[dict[str, bytes], str]:
    """The ``coco/`` members of a build and the manifest's ``coco_gt`` line.

    Where the 2D ground truth cannot be made (no masks, not a BOP tree), the members are
    empty, the line says why, and a warning says that 2D scoring will be unavailable
    (an error instead with ``required``).
    """
    import warnings

    from u6d_bench.datasets.bop import BopDataset
    from u6d_bench.errors import U6DWarning

    # GraspNet, YCB-V's own layout: label images, no per-instance BOP masks (GraspNet
    # trees have scene folders too, so the layout is told by the class, not by attributes)
    if not isinstance(dataset, BopDataset):
        if required:
            raise U6DError("this layout has no per-instance masks: no 2D ground truth",
                           hint="build without --with-masks.")
        return {}, "not stored: this layout has no per-instance masks"
    if tables is None:
        reason, err = "not stored: the BOP tables could not be read", None
    else:
        try:
            gt = read_coco_gt(dataset, tables)
        except U6DError as e:
            err, reason = e, f"not stored: {e.message}"
        else:
            members = coco_members(gt)
            n = int(gt.ann["modal"].sum())
            size = sum(len(b) for b in members.values())
            return members, (f"stored: {n} visible masks of {len(gt.images['im_id'])} images "
                             f"from {gt.source} ({size / 1e6:.2f} MB before compression)")
    if required:
        if err is not None:
            raise err
        raise U6DError(f"no 2D ground truth: {reason}",
                       hint="build without --with-masks, or from a BOP tree with mask_visib/.")
    warnings.warn(f"the bundle will not support 2D scoring (u6d-eval --coco): {reason}",
                  U6DWarning, stacklevel=3)
    return {}, reason
