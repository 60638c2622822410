"""``u6d-vis``'s library side: choose images or instances, draw overlays, write a gallery.

:func:`make_gallery` scores the results (ADD, ADD-S, IADD and the chosen metric), picks
what to show (given images, the N worst instances by the chosen metric, or N random
images), renders every estimate (and, unless the split's GT is hidden, the GT and
optionally its nearest symmetric copy) with :func:`~u6d_bench.evaluation.vis.draw.render_poses`,
and writes one PNG per picture plus a static ``index.html`` (no JavaScript).

Hidden GT: a bundle whose manifest has ``"gt_hidden": true`` (leaderboard test splits),
or ``hide_gt=True``, never shows GT outlines, symmetric copies or per-instance errors.
"""

from __future__ import annotations

import dataclasses
import html
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.evaluation.vis import draw
from u6d_bench.files import make_dir

if TYPE_CHECKING:
    import pandas as pd

    from u6d_bench.records import Bundle, ResultTable

#: Metrics always scored for the tables (plus the chosen one).
TABLE_METRICS = ("ADD", "ADD-S", "IADD")
#: Crops (--worst) are upscaled so their shorter side is at least this many pixels.
CROP_MIN_SIDE = 320


def gt_hidden(bundle) -> bool:
    """Whether the bundle marks its GT as hidden (manifest ``gt_hidden``)."""
    return bool(bundle.manifest.get("gt_hidden", False))


@dataclass(frozen=True)
class Panel:
    """One picture of the gallery.

    Attributes
    ----------
    png : str
        File name, relative to the gallery folder.
    title : str
    rows : list of dict
        The table beside the picture: column -> text.
    """

    png: str
    title: str
    rows: list = field(default_factory=list)


@dataclass(frozen=True)
class Gallery:
    """What :func:`make_gallery` wrote: ``index`` (index.html) and the panels."""

    index: Path
    panels: list
    columns: list
    #: --worst: instances passed over because their image is not on disk (worse ones
    #: first), as (scene_id, im_id, the missing file or None).
    skipped: list = dataclasses.field(default_factory=list)


# ---------------------------------------------------------------------- data access
def no_images_error(bundle, detail: str = "", root=None) -> U6DError:
    """The images are not there: ``detail`` says what was missing; the hint asks for
    ``--data ROOT`` only where no folder was given (``root`` None)."""
    if root is None:
        return U6DError(
            "the images are not available" + (f" ({detail})" if detail else "")
            + ": a bundle carries poses and cameras only, no RGB or depth",
            path=getattr(bundle, "path", None),
            hint="pass --data ROOT, the dataset folder the bundle was built from.",
        )
    return U6DError(
        f"cannot draw from --data {root}" + (f": {detail}" if detail else ""),
        path=getattr(bundle, "path", None),
        hint="check that it is the dataset folder the bundle was built from (the same "
             "split and camera), or choose images that are on disk (--images).",
    )


def open_images(bundle, root=None, scenes: Sequence[int] | None = None):
    """The bundle's dataset loader (for its frames and meshes), or a clear error."""
    from u6d_bench.datasets.base import dataset_for_bundle

    if root is None and not bundle.manifest.get("source_root"):
        raise no_images_error(bundle)
    where = root if root is not None else bundle.manifest.get("source_root")
    if not Path(where).is_dir():
        raise no_images_error(bundle, f"{where} is not a folder", root)
    kw = {} if scenes is None else {"scenes": sorted({int(s) for s in scenes})}
    try:
        return dataset_for_bundle(bundle, root, **kw)
    except U6DError as e:
        detail = e.message + (f" ({e.path})" if e.path is not None else "")
        raise no_images_error(bundle, detail, root) from None


def image_on_disk(frame) -> bool:
    """Whether the frame's colour or depth image file exists."""
    return frame is not None and any(
        p is not None and Path(p).is_file() for p in (frame.rgb_path, frame.depth_path))


def frame_image(frame, bundle=None, root=None) -> np.ndarray:
    """The frame's RGB, else its depth shaded grey; a clear error if neither exists."""
    from u6d_bench.datasets.images import read_depth_m, read_rgb

    if frame.rgb_path is not None and Path(frame.rgb_path).is_file():
        return read_rgb(frame)
    if frame.depth_path is not None and Path(frame.depth_path).is_file():
        return draw.shade_depth(read_depth_m(frame))
    missing = frame.rgb_path or frame.depth_path
    raise no_images_error(bundle, f"no colour or depth image {missing} for scene "
                          f"{frame.scene_id} image {frame.im_id}", root)


class MeshCache:
    """obj_id -> RenderMesh, loaded once from the dataset's model files."""

    def __init__(self, objects: dict):
        self.objects = objects
        self._cache: dict[int, draw.RenderMesh] = {}

    def __call__(self, obj_id: int) -> draw.RenderMesh:
        oid = int(obj_id)
        if oid not in self._cache:
            if oid not in self.objects:
                raise U6DError("the dataset has no model of this object", obj=oid,
                               hint="pass the --data folder the bundle was built from.")
            self._cache[oid] = draw.RenderMesh.from_trimesh(self.objects[oid].load_mesh())
        return self._cache[oid]


# ---------------------------------------------------------------------- selection
def parse_image_ids(texts: Sequence[str]) -> list[tuple[int, int]]:
    """``["48/0", "48/12"]`` -> ``[(48, 0), (48, 12)]``."""
    out = []
    for t in texts:
        parts = str(t).replace(":", "/").split("/")
        try:
            if len(parts) != 2:
                raise ValueError
            out.append((int(parts[0]), int(parts[1])))
        except ValueError:
            raise U6DError(f"cannot read image {t!r}",
                           hint="write images as SCENE/IM, e.g. 48/0.") from None
    return out


def _check_images(bundle, ids):
    known = set(zip(bundle.images.scene_id.tolist(), bundle.images.im_id.tolist()))
    bad = [f"{s}/{i}" for s, i in ids if (s, i) not in known]
    if bad:
        raise U6DError(f"images {', '.join(bad[:5])} are not in split {bundle.split!r}",
                       hint="choose SCENE/IM of the split (u6d-bench info lists them).")


def worst_instances(errors, metric_col: str, n: int) -> np.ndarray:
    """Rows (GT indices) of the ``n`` matched instances with the largest finite error."""
    e = np.asarray(errors[metric_col], dtype=np.float64)
    ok = np.flatnonzero(np.isfinite(e))
    order = ok[np.argsort(-e[ok], kind="stable")]
    return order[: int(n)]


def random_images(bundle, results, n: int, seed: int) -> list[tuple[int, int]]:
    """``n`` random images that have GT or an estimate (reproducible with ``seed``)."""
    keys = set(zip(bundle.gt.scene_id.tolist(), bundle.gt.im_id.tolist()))
    keys |= set(zip(results.scene_id.tolist(), results.im_id.tolist()))
    pool = sorted(keys)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(pool), size=min(int(n), len(pool)), replace=False)
    return [pool[i] for i in sorted(pick)]


# ---------------------------------------------------------------------- one picture
@dataclass
class _Context:
    bundle: Bundle
    results: ResultTable
    errors: pd.DataFrame
    cols: dict  # display name -> errors column in metres
    metric: str
    meshes: MeshCache
    frames: dict
    show_gt: bool
    symmetric: bool
    results_line: np.ndarray  # the result file's own line numbers, for the tables
    root: object = None  # the --data folder, if one was given (for the errors)


def _fmt_mm(v) -> str:
    return "missing" if not np.isfinite(v) else f"{1000 * v:.1f}"


def _picture(ctx: _Context, scene: int, im: int, est_rows: np.ndarray, gt_rows: np.ndarray,
             crop: bool):
    """Draw one picture: returns (image (H, W, 3) uint8, table rows)."""
    b, res, err = ctx.bundle, ctx.results, ctx.errors
    frame = ctx.frames.get((scene, im))
    if frame is None:
        raise no_images_error(b, f"the dataset has no image scene {scene} image {im}",
                              ctx.root)
    image = frame_image(frame, b, ctx.root)
    K, W, H = frame.K, image.shape[1], image.shape[0]
    est = draw.render_poses([ctx.meshes(o) for o in res.obj_id[est_rows]], res.R[est_rows],
                            res.t_m[est_rows], K, W, H)
    gtm = symm = None
    if ctx.show_gt and len(gt_rows):
        gt = b.gt
        gtm = draw.render_poses([ctx.meshes(o) for o in gt.obj_id[gt_rows]], gt.R[gt_rows],
                                gt.t_m[gt_rows], K, W, H).silhouettes
        if ctx.symmetric:
            symm = _symmetric_masks(ctx, gt_rows, K, W, H)
    # Which GT row each estimate matched (chosen metric), by result-file line.
    line_col = f"{ctx.cols[ctx.metric][:-2]}_line"
    gt_of_est = {int(li) - 1: int(r) for r, li in enumerate(err[line_col].to_numpy()) if li > 0}
    scale = 1
    if crop:
        x0, y0, x1, y1 = draw.crop_box(np.concatenate(
            [est.silhouettes] + ([gtm] if gtm is not None else [])), W, H)
        image = image[y0:y1, x0:x1]
        up = draw.upscale(image, CROP_MIN_SIDE)
        scale = up.shape[0] // max(1, image.shape[0])

        def cut(a):
            a = a[..., y0:y1, x0:x1]
            return np.repeat(np.repeat(a, scale, axis=-2), scale, axis=-1)

        image = up
        est = draw.PoseRendering(cut(est.silhouettes), cut(est.depth))
        gtm = None if gtm is None else cut(gtm)
        symm = None if symm is None else cut(symm)
    pic = draw.overlay(image, est, gtm, symm, line_px=2 if scale == 1 else 1 + scale)
    labels, rows = [], []
    for j, e in enumerate(est_rows.tolist()):
        name = b.names.get(int(res.obj_id[e]), str(res.obj_id[e]))
        text = f"{name} {res.score[e]:.2f}"
        row = {"object": name, "score": f"{res.score[e]:.3f}",
               "line": str(int(ctx.results_line[e]))}
        g = gt_of_est.get(e)
        if ctx.show_gt:
            for m, col in ctx.cols.items():
                row[f"{m} (mm)"] = _fmt_mm(err[col].iloc[g]) if g is not None else "extra"
            if g is not None:
                text += f" {ctx.metric} {_fmt_mm(err[ctx.cols[ctx.metric]].iloc[g])} mm"
        ys, xs = np.nonzero(est.silhouettes[j])
        if len(xs):
            labels.append(((int(xs.min()), int(ys.min()) - 20), text))
        rows.append(row)
    if ctx.show_gt:
        matched = set(gt_of_est.values())
        for g in gt_rows.tolist():
            if g not in matched:
                rows.append({"object": str(err["obj_name"].iloc[g]), "score": "-",
                             "line": "-", **{f"{m} (mm)": "missing" for m in ctx.cols}})
    return draw.draw_labels(pic, labels), rows


def _symmetric_masks(ctx, gt_rows, K, W, H):
    """Silhouettes of the nearest symmetric GT copy per matched GT row (others: empty)."""
    from u6d_bench.evaluation.vis.symmetric import nearest_symmetric_pose

    b, res, err = ctx.bundle, ctx.results, ctx.errors
    lines = err["iadd_line"].to_numpy()[gt_rows]
    out = np.zeros((len(gt_rows), H, W), dtype=bool)
    for i, (g, li) in enumerate(zip(gt_rows.tolist(), lines.tolist())):
        if li <= 0:
            continue
        e, o = li - 1, b.objects[int(b.gt.obj_id[g])]
        R, t = nearest_symmetric_pose(res.R[e:e + 1], res.t_m[e:e + 1], b.gt.R[g:g + 1],
                                      b.gt.t_m[g:g + 1], o.points, o.spec)
        out[i] = draw.render_poses([ctx.meshes(o.obj_id)], R, t, K, W, H).silhouettes[0]
    return out


# ---------------------------------------------------------------------- gallery
def make_gallery(
    bundle, results, out_dir, *, data_root=None, images: Sequence[str] | None = None,
    worst: int | None = None, random: int | None = None, seed: int = 0,
    metric: str = "IADD", symmetric: bool = False, hide_gt: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Gallery:
    """Draw overlays and write ``out_dir/index.html`` with one PNG per picture.

    Parameters
    ----------
    bundle : Bundle
    results : ResultTable
    out_dir : str or Path
    data_root : str or Path, optional
        The dataset folder (default: the bundle's ``source_root``); images and meshes
        are read from it.
    images : sequence of "SCENE/IM", optional
        Whole images to draw.
    worst : int, optional
        The N matched instances with the largest ``metric`` error, one crop each.
    random : int, optional
        N random images (``seed``).
    metric : str
        The error in the labels and for ``worst`` (a metric in metres).
    symmetric : bool
        Also outline the nearest symmetric copy of the GT that IADD chose.
    hide_gt : bool
        Never show GT (also implied by the bundle's ``gt_hidden``).
    progress : callable(done, total), optional

    Returns
    -------
    Gallery
    """
    from PIL import Image

    from u6d_bench.evaluation.evaluate import display_name, evaluate, metric_key
    from u6d_bench.metrics.registry import METRICS

    key = metric_key(metric)
    if METRICS[key].unit != "m":
        raise U6DError(f"--metric {metric} is not in metres",
                       hint="use ADD, ADD-S, IADD, ACPD, MCPD or MSSD.")
    mname = display_name(key)
    show_gt = not (hide_gt or gt_hidden(bundle))
    if worst is not None and not show_gt:
        raise U6DError("--worst ranks instances by their GT error, and this split's GT is "
                       "hidden", hint="use --images or --random.")
    if not images and worst is None and random is None:
        worst = 10
    # Lines become row numbers (1-based) so matched estimates map back to rows.
    line = np.asarray(results.line).copy()
    table = dataclasses.replace(results, line=np.arange(1, len(results) + 1))
    names = list(dict.fromkeys(list(TABLE_METRICS) + [mname]))
    ev = evaluate(bundle, table, metrics=names)
    err = ev.errors
    cols = {display_name(metric_key(m)): f"{metric_key(m)}_m" for m in names}

    jobs: list[tuple[int, int, np.ndarray, np.ndarray, bool, str]] = []
    gsc, gim = bundle.gt.scene_id, bundle.gt.im_id
    for s, i in parse_image_ids(images or []) + (
            random_images(bundle, results, random, seed) if random else []):
        _check_images(bundle, [(s, i)])
        est = np.flatnonzero((results.scene_id == s) & (results.im_id == i))
        gts = np.flatnonzero((gsc == s) & (gim == i))
        jobs.append((s, i, est, gts, False, f"scene {s} image {i}"))
    ranked = worst_instances(err, f"{key}_m", len(err)) if worst else np.zeros(0, int)
    if not jobs and not len(ranked):
        raise U6DError("nothing to draw (no matched instance or image selected)",
                       hint="check the results cover the split, or pass --images.")
    scenes = {j[0] for j in jobs} | {int(gsc[g]) for g in ranked.tolist()}
    ds = open_images(bundle, data_root, scenes=sorted(scenes))
    frames = {(f.scene_id, f.im_id): f for f in ds.frames()}
    skipped: list[tuple[int, int, object]] = []
    if worst:
        # The worst instances among those whose image is on disk (a partial copy of a
        # dataset is common): the others are passed over and counted.
        lines = err[f"{key}_line"].to_numpy()
        rank = 0
        for g in ranked.tolist():
            s, i = int(gsc[g]), int(gim[g])
            frame = frames.get((s, i))
            if not image_on_disk(frame):
                skipped.append((s, i, None if frame is None else (
                    frame.rgb_path or frame.depth_path)))
                continue
            rank += 1
            jobs.append((s, i, np.array([lines[g] - 1]), np.array([g]), True,
                         f"#{rank} worst {mname}: {err['obj_name'].iloc[g]}, scene {s} "
                         f"image {i}"))
            if rank == worst:
                break
        if rank == 0:
            s, i, missing = skipped[0]
            what = (f"e.g. {missing}" if missing is not None
                    else f"e.g. scene {s} image {i} is not in it")
            raise no_images_error(
                bundle, f"none of the {len(skipped)} matched instances has its image on "
                f"disk ({what})", data_root if data_root is not None else
                bundle.manifest.get("source_root"))
    ctx = _Context(bundle, table, err, cols, mname, MeshCache(ds.objects()), frames, show_gt,
                   symmetric, line, data_root)
    out = Path(out_dir)
    make_dir(out, hint="choose another -o.")
    panels = []
    for n, (s, i, est, gts, crop, title) in enumerate(jobs):
        pic, rows = _picture(ctx, s, i, est, gts, crop)
        name = f"{n + 1:03d}_{s}_{i}{'_crop' if crop else ''}.png"
        Image.fromarray(pic).save(out / name, optimize=True)
        panels.append(Panel(png=name, title=title, rows=rows))
        if progress is not None:
            progress(n + 1, len(jobs))
    columns = ["object", "score", "line"] + ([f"{m} (mm)" for m in cols] if show_gt else [])
    index = out / "index.html"
    index.write_text(gallery_html(panels, columns, bundle, metric=mname, show_gt=show_gt,
                                  symmetric=symmetric), encoding="utf-8")
    return Gallery(index=index, panels=panels, columns=columns, skipped=skipped)


_CSS = """body{font-family:sans-serif;margin:1em;background:#fafafa;color:#222}
.panel{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start;margin:0 0 1.5em;padding:.5em;
background:#fff;border:1px solid #ddd}
.panel figure{margin:0}
.panel img{max-width:min(640px,62vw);height:auto}
table{border-collapse:collapse;font-size:13px}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right;white-space:nowrap}
td:first-child,th:first-child{text-align:left}
.key span{display:inline-block;width:1em;height:1em;vertical-align:middle;margin:0 .3em}"""


def gallery_html(panels: Sequence[Panel], columns: Sequence[str], bundle, *, metric: str,
                 show_gt: bool, symmetric: bool) -> str:
    """The static gallery page: each picture with its error table (no JavaScript)."""
    esc = html.escape

    def swatch(rgb, text):
        return f'<span style="background:rgb{tuple(rgb)}"></span>{esc(text)}'

    key = [swatch(draw.EST_COLOR, "estimate (fill shaded by depth)")]
    if show_gt:
        key.append(swatch(draw.GT_COLOR, "ground truth"))
        if symmetric:
            key.append(swatch(draw.SYM_COLOR, "nearest symmetric GT (IADD's choice)"))
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>u6d-vis: {esc(bundle.split)}</title><style>{_CSS}</style></head><body>",
             f"<h1>u6d-vis: split {esc(bundle.split)}</h1>",
             f'<p class="key">{" ".join(key)}</p>',
             f"<p>Labels: object, score{', ' + esc(metric) + ' error' if show_gt else ''}."
             + ("" if show_gt else " The GT of this split is hidden: estimates only.")
             + "</p>"]
    head = "".join(f"<th>{esc(c)}</th>" for c in columns)
    for p in panels:
        body = "".join("<tr>" + "".join(f"<td>{esc(str(r.get(c, '')))}</td>" for c in columns)
                       + "</tr>" for r in p.rows)
        parts.append(f'<div class="panel"><figure><img src="{esc(p.png)}" alt="{esc(p.title)}">'
                     f"<figcaption>{esc(p.title)}</figcaption></figure>"
                     f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
