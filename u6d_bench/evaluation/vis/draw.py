"""Pose overlays: render a model at a pose, draw its outline and a depth-shaded fill.

Rendering goes through one function, :func:`render_poses`, which calls the synthetic
generator's numpy z-buffer (:func:`u6d_bench.datasets.synth.render.render`, no OpenGL);
a different CPU renderer (the VSD depth renderer) can replace it there alone.
Images are (H, W, 3) uint8 RGB; masks (H, W) bool; depths in metres (0 = nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from u6d_bench.errors import U6DError

#: RGB colours (0-255) of what is drawn.
EST_COLOR = (255, 140, 0)  # orange: estimates (outline and fill)
GT_COLOR = (40, 220, 60)  # green: ground truth (outline)
SYM_COLOR = (0, 200, 255)  # cyan: the symmetric copy of the GT that IADD chose
#: Opacity of the estimate's fill.
FILL_ALPHA = 0.45


@dataclass(frozen=True, eq=False)
class RenderMesh:
    """A mesh ready for rendering: model frame, metres.

    Parameters
    ----------
    vertices : (V, 3) float, metres
    faces : (F, 3) int
    normals : (V, 3) float
        Unit vertex normals.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray

    @classmethod
    def from_trimesh(cls, mesh) -> RenderMesh:
        return cls(
            np.asarray(mesh.vertices, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.int64),
            np.asarray(mesh.vertex_normals, dtype=np.float64),
        )


@dataclass(frozen=True, eq=False)
class PoseRendering:
    """What :func:`render_poses` returns for M posed meshes.

    Attributes
    ----------
    silhouettes : (M, H, W) bool
        Each mesh's full mask, ignoring the others.
    depth : (M, H, W) float
        Each mesh's own depth in metres (0 outside its silhouette).
    """

    silhouettes: np.ndarray
    depth: np.ndarray


def render_poses(
    meshes: Sequence[RenderMesh], R: np.ndarray, t_m: np.ndarray, K: np.ndarray,
    width: int, height: int,
) -> PoseRendering:
    """Render each mesh at its pose, separately (the one place that calls a renderer).

    Parameters
    ----------
    meshes : sequence of RenderMesh, length M
    R : (M, 3, 3) float
        Model -> camera rotations.
    t_m : (M, 3) float
        Translations, metres.
    K : (3, 3) float
        Intrinsics, pixels.
    width, height : int
        Image size, pixels.

    Returns
    -------
    PoseRendering
    """
    from u6d_bench.datasets.synth.render import Camera, render

    cam = Camera(K=np.asarray(K, dtype=np.float64), width=int(width), height=int(height))
    M = len(meshes)
    sil = np.zeros((M, int(height), int(width)), dtype=bool)
    depth = np.zeros((M, int(height), int(width)))
    for i, m in enumerate(meshes):
        V = m.vertices @ np.asarray(R[i]).T + np.asarray(t_m[i])
        N = m.normals @ np.asarray(R[i]).T
        r = render([(V, m.faces, N)], cam)
        sil[i] = r.silhouettes[0]
        depth[i] = r.depth
    return PoseRendering(silhouettes=sil, depth=depth)


def outline(mask: np.ndarray, width_px: int = 2) -> np.ndarray:
    """The inner border of a mask, ``width_px`` pixels wide, (H, W) bool."""
    from scipy.ndimage import binary_erosion

    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return mask.copy()
    inner = binary_erosion(mask, iterations=int(width_px), border_value=0)
    return mask & ~inner


def shade_depth(depth_m: np.ndarray) -> np.ndarray:
    """A depth image as grey RGB (near bright, far dark; no depth black), (H, W, 3) uint8."""
    d = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    out = np.zeros(d.shape + (3,), dtype=np.uint8)
    if valid.any():
        lo, hi = np.percentile(d[valid], [1, 99])
        span = max(hi - lo, 1e-6)
        g = 1.0 - np.clip((d - lo) / span, 0, 1)
        out[valid] = (40 + 200 * g[valid, None]).astype(np.uint8)
    return out


def overlay(
    image: np.ndarray, est: PoseRendering, gt_masks: np.ndarray | None = None,
    sym_masks: np.ndarray | None = None, *, line_px: int = 2,
) -> np.ndarray:
    """Draw estimates (translucent depth-shaded fill + outline), GT outlines and dashed
    outlines of the symmetric GT copies.

    Parameters
    ----------
    image : (H, W, 3) uint8
    est : PoseRendering
        The estimates.
    gt_masks, sym_masks : (G, H, W) bool, optional
        Ground truth and its nearest symmetric copies (outlines only).

    Returns
    -------
    (H, W, 3) uint8
        A new image.
    """
    img = np.asarray(image, dtype=np.float64).copy()
    if img.shape[:2] != est.silhouettes.shape[1:]:
        raise U6DError(f"image is {img.shape[1]}x{img.shape[0]} but the camera of the split "
                       f"says {est.silhouettes.shape[2]}x{est.silhouettes.shape[1]}",
                       hint="pass the --data folder the bundle was built from.")
    col = np.asarray(EST_COLOR, dtype=np.float64)
    # Fill: nearest surface of all estimates, shaded by depth (near bright).
    any_est = est.silhouettes.any(axis=0)
    if any_est.any():
        dv = np.where(est.silhouettes, est.depth, np.inf).min(axis=0)[any_est]
        lo, hi = dv.min(), dv.max()
        shade = 1.0 - 0.6 * (dv - lo) / max(hi - lo, 1e-6)  # near bright, far dark
        a = FILL_ALPHA
        img[any_est] = (1 - a) * img[any_est] + a * col[None] * shade[:, None]
    for m in () if gt_masks is None else gt_masks:
        img[outline(m, line_px)] = GT_COLOR
    if sym_masks is not None:  # dashed, so that a copy equal to the GT shows both colours
        yy, xx = np.indices(img.shape[:2])
        dash = ((xx + yy) // (4 * line_px)) % 2 == 0
        for m in sym_masks:
            img[outline(m, line_px) & dash] = SYM_COLOR
    for m in est.silhouettes:
        img[outline(m, line_px)] = col
    return np.clip(img, 0, 255).round().astype(np.uint8)


def crop_box(masks: np.ndarray, width: int, height: int, pad: float = 0.25,
             min_px: int = 96) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) around the union of masks, padded; the whole image if empty."""
    union = np.asarray(masks, dtype=bool).reshape(-1, height, width).any(axis=0)
    if not union.any():
        return 0, 0, int(width), int(height)
    ys, xs = np.nonzero(union)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    side = max(x1 - x0, y1 - y0, min_px) * (1 + 2 * pad)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    x0 = int(max(0, np.floor(cx - side / 2)))
    y0 = int(max(0, np.floor(cy - side / 2)))
    x1 = int(min(width, np.ceil(cx + side / 2)))
    y1 = int(min(height, np.ceil(cy + side / 2)))
    return x0, y0, x1, y1


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - pillow < 10.1
        return ImageFont.load_default()


def draw_labels(image: np.ndarray, labels: Sequence[tuple[tuple[int, int], str]],
                size: int = 13) -> np.ndarray:
    """Write text labels (anchor pixel (x, y), text) on dark boxes; returns a new image."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(np.ascontiguousarray(image))
    dr = ImageDraw.Draw(im)
    font = _font(size)
    W, H = im.size
    boxes = [dr.textbbox((0, 0), text, font=font) for _, text in labels]
    sizes = [(int(b[2] - b[0]) + 6, int(b[3] - b[1]) + 6) for b in boxes]
    spots = place_labels([xy for xy, _ in labels], sizes, W, H)
    for (x, y), (w, h), box, (_, text) in zip(spots, sizes, boxes, labels):
        dr.rectangle([x, y, x + w, y + h], fill=(0, 0, 0))
        dr.text((x + 3 - box[0], y + 3 - box[1]), text, fill=(255, 255, 255), font=font)
    return np.asarray(im)


def place_labels(anchors: Sequence[tuple[int, int]], sizes: Sequence[tuple[int, int]],
                 W: int, H: int) -> list[tuple[int, int]]:
    """Top-left corners for label boxes near their anchors that do not overlap.

    Greedy, in order: each box goes to its anchor (clamped into the image) if that is
    free, else to the nearest free spot a whole number of box heights above or below
    (then beside) it. Where the image is too crowded for any free spot, the anchor is
    kept (overlap is then unavoidable).

    Parameters
    ----------
    anchors : sequence of (x, y) pixels
    sizes : sequence of (w, h) pixels
    W, H : int
        Image width and height, pixels.

    Returns
    -------
    list of (x, y)
        One corner per label, inside the image where the box fits.
    """
    placed: list[tuple[int, int, int, int]] = []

    def clamp(x, y, w, h):
        return int(min(max(0, x), max(0, W - w))), int(min(max(0, y), max(0, H - h)))

    def free(x, y, w, h):
        return all(x + w <= a or a + c <= x or y + h <= b or b + d <= y
                   for a, b, c, d in placed)

    out = []
    for (ax, ay), (w, h) in zip(anchors, sizes):
        x0, y0 = clamp(ax, ay, w, h)
        spot = (x0, y0)
        if not free(x0, y0, w, h):
            tries = [(x0, y0 + k * s * (h + 1)) for k in range(1, 2 * (H // max(h, 1)) + 2)
                     for s in (1, -1)]
            tries += [(x0 + s * k * (w + 1), y0) for k in range(1, 4) for s in (1, -1)]
            for x, y in tries:
                if 0 <= x <= W - w and 0 <= y <= H - h and free(x, y, w, h):
                    spot = (x, y)
                    break
        placed.append((spot[0], spot[1], w, h))
        out.append(spot)
    return out


def upscale(image: np.ndarray, min_side: int) -> np.ndarray:
    """Nearest-neighbour upscale by an integer factor so the shorter side is >= min_side."""
    h, w = image.shape[:2]
    k = int(np.ceil(min_side / max(1, min(h, w))))
    if k <= 1:
        return image
    return np.repeat(np.repeat(image, k, axis=0), k, axis=1)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    union = (a | b).sum()
    return 1.0 if union == 0 else float((a & b).sum() / union)
