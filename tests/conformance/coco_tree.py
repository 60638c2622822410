"""Masks and COCO result files for the 2D conformance tests (``test_coco_toolkit.py``).

``add_masks`` gives the LM-O-like tree of ``trees.py`` (whose instances include
visibilities under 0.1) a ``mask/`` and ``mask_visib/`` image per instance: blobs of
every COCO area range (small < 32², medium, large > 96²), a few tiny (1-4 pixels), one
instance with an empty visible mask (left out), one with a visible mask but an empty full
mask (in the modal annotations, not the amodal ones), and one image whose masks are all
empty (an image without GT).

``coco_results`` writes detections: noisy copies of each visible mask (shifted, grown,
shrunk) with scores from a small set (ties within and across images), tiny ones,
detections of objects absent from their image, detections in the empty image, one image
with more than 100 detections (COCO's cap), a consistent time per image.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

H, W = 480, 640
SCORES = (0.25, 0.5, 0.75, 0.9)
EMPTY_IMAGE = (3, 2)
CROWDED_IMAGE = (2, 1)


def _write_png(path: Path, mask: np.ndarray) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(mask.astype(np.uint8) * 255).save(path)


def _blob(rng, h, w, cy, cx) -> np.ndarray:
    """An ellipse of about h x w pixels centred at (cy, cx), clipped to the image."""
    yy, xx = np.mgrid[0:H, 0:W]
    return ((yy - cy) / max(h / 2, 0.5)) ** 2 + ((xx - cx) / max(w / 2, 0.5)) ** 2 <= 1.0


def add_masks(root: Path, seed: int = 0) -> dict:
    """Write mask/ and mask_visib/ for every instance of the tree; return what was made."""
    rng = np.random.default_rng(seed)
    made = {"empty_visib": [], "empty_full": [], "tiny": []}
    n = 0
    for sdir in sorted((root / "test").iterdir()):
        s = int(sdir.name)
        gt = json.loads((sdir / "scene_gt.json").read_text())
        for im_key, insts in gt.items():
            im = int(im_key)
            for k, _ in enumerate(insts):
                n += 1
                size = [(12, 14), (50, 60), (140, 120), (25, 30), (90, 110)][n % 5]
                cy, cx = rng.uniform(20, H - 20), rng.uniform(20, W - 20)
                if n % 7 == 0:  # part of it outside the image: clipped boxes
                    cy, cx = 5.0, W - 10.0
                full = _blob(rng, size[0] * 1.3, size[1] * 1.3, cy, cx)
                vis = full & _blob(rng, size[0], size[1], cy + 3, cx - 2)
                if n % 9 == 4:  # tiny
                    vis = np.zeros((H, W), bool)
                    y, x = int(cy), int(cx)
                    vis[y:y + 1 + n % 2, x:x + 1 + n % 3] = True
                    full = full | vis
                    made["tiny"].append((s, im, k))
                if (s, im) == EMPTY_IMAGE:
                    vis = np.zeros((H, W), bool)
                    full = vis.copy()
                elif n == 6:
                    vis = np.zeros((H, W), bool)
                    made["empty_visib"].append((s, im, k))
                elif n == 11:
                    full = np.zeros((H, W), bool)
                    made["empty_full"].append((s, im, k))
                _write_png(sdir / "mask" / f"{im:06d}_{k:06d}.png", full)
                _write_png(sdir / "mask_visib" / f"{im:06d}_{k:06d}.png", vis)
    return made


def _box(mask: np.ndarray) -> list[float]:
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    if len(rows) == 0:
        return [0.0, 0.0, 1.0, 1.0]
    return [float(cols[0]), float(rows[0]), float(cols[-1] - cols[0] + 1),
            float(rows[-1] - rows[0] + 1)]


def _encode(mask: np.ndarray) -> dict:
    from u6d_bench.geometry.rle import encode_mask

    return encode_mask(mask)


def _read(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im) > 0


def coco_results(root: Path, seed: int = 1, *, with_bbox: bool = True) -> list[dict]:
    """Detections for the tree (module docstring), as BOP's COCO result records."""
    from scipy.ndimage import binary_dilation, binary_erosion

    rng = np.random.default_rng(seed)
    info = json.loads((root / "models" / "models_info.json").read_text())
    all_objs = sorted(int(k) for k in info)
    out = []
    for sdir in sorted((root / "test").iterdir()):
        s = int(sdir.name)
        gt = json.loads((sdir / "scene_gt.json").read_text())
        for im_key, insts in sorted(gt.items(), key=lambda kv: int(kv[0])):
            im = int(im_key)
            t = round(0.1 + 0.01 * im + 0.05 * s, 3)
            present = {g["obj_id"] for g in insts}
            dets = []
            for k, g in enumerate(insts):
                vis = _read(sdir / "mask_visib" / f"{im:06d}_{k:06d}.png")
                if not vis.any() or rng.uniform() < 0.1:
                    continue
                for _ in range(int(rng.integers(1, 4))):
                    m = np.roll(vis, (int(rng.integers(-6, 7)), int(rng.integers(-6, 7))),
                                axis=(0, 1))
                    op = rng.integers(0, 3)
                    if op == 1:
                        m = binary_dilation(m, iterations=int(rng.integers(1, 4)))
                    elif op == 2 and m.sum() > 200:
                        m = binary_erosion(m, iterations=int(rng.integers(1, 4)))
                    dets.append((g["obj_id"], float(rng.choice(SCORES)), m))
                if rng.uniform() < 0.3:  # the right mask under the wrong object
                    other = [o for o in all_objs if o != g["obj_id"]]
                    dets.append((int(rng.choice(other)), 0.5, vis))
            absent = [o for o in all_objs if o not in present]
            if absent:  # an object that is not in the image
                m = np.zeros((H, W), bool)
                m[100:160, 200:280] = True
                dets.append((absent[0], 0.75, m))
            if (s, im) == EMPTY_IMAGE:
                m = np.zeros((H, W), bool)
                m[300:340, 50:90] = True
                dets.append((10, 0.9, m))
            tiny = np.zeros((H, W), bool)
            tiny[int(rng.integers(0, H)), int(rng.integers(0, W))] = True
            dets.append((int(rng.choice(sorted(present))), 0.25, tiny))
            if (s, im) == CROWDED_IMAGE:
                for _ in range(110):  # past COCO's 100 detections per image, tied scores
                    m = np.zeros((H, W), bool)
                    y, x = int(rng.integers(0, H - 30)), int(rng.integers(0, W - 30))
                    m[y:y + int(rng.integers(2, 30)), x:x + int(rng.integers(2, 30))] = True
                    dets.append((int(rng.choice(sorted(present))),
                                 float(rng.choice(SCORES[:2])), m))
            for o, sc, m in dets:
                rec = {"scene_id": s, "image_id": im, "category_id": int(o), "score": sc,
                       "segmentation": _encode(m), "time": t}
                if with_bbox:
                    rec["bbox"] = _box(m)
                out.append(rec)
    order = rng.permutation(len(out))  # file order matters only among ties: shuffle it
    return [out[i] for i in order]
