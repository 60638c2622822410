"""The clutter table of docs/baselines.md: every baseline on `clutter` novel objects.

    python benchmarks/make_clutter_table.py                 # the documented subset
    python benchmarks/make_clutter_table.py --full          # all 20 x 10 frames (hours)
    python benchmarks/make_clutter_table.py --check         # compare, write nothing

Renders the `clutter` preset (seed 0, novel objects; by default its first ``--scenes 4``
scenes with ``--frames 2`` frames each, because five methods on the full preset take
hours on a 2-core CPU), builds its bundle, runs dbscan-icp, fpfh-ransac, sift-ransac,
3dcor (shipped checkpoint) and 3dcor without SPN (``-O no_spn=true``), scores each like
``u6d-eval --metrics ADD,ADD-S,IADD`` and writes the table, beside the paper's Table 1
(GraspNet novel objects), into the block between ``<!-- BEGIN generated:clutter-table -->``
and ``<!-- END generated:clutter-table -->`` of docs/baselines.md. A second block
(``clutter-diagnostics``) holds what explains the order, measured against the ground truth
on the same frames:

- *segment IoU*: for the clustering methods, the best IoU (pixels) of any DBSCAN cluster
  with the instance's visible mask (an upper bound on what their assignment can pick);
  for 3dcor, the IoU of the SPN's segment (after the paper's post-processing);
- *match inlier ratio*: the fraction of the matches a method hands to PROSAC that the
  ground-truth pose maps within 1 cm (for symmetric objects: under any symmetry
  element): FPFH matches on the best cluster, SIFT matches of the pooled top templates,
  3dcor's kept OSCN pairs (on its segment; without SPN, on the whole scene).

A method whose extra is not installed is left out with a note.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from u6d_bench.baselines.cor3d.estimator import FIRST_WEIGHTS  # no torch import

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_baseline_tables import (  # noqa: E402
    _load,
    _median_time,
    cell,
    commit,
    disagreements,
    machine,
    match_cell,
    read_block,
    replace_block,
)

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "baselines.md"
COMMAND = "python benchmarks/make_clutter_table.py"
INLIER_M = 0.01

#: key -> (column label, method, options, paper's row in Table 1)
RUNS = {
    "dbscan-icp": ("`dbscan-icp`", "dbscan-icp", {}, "ICP + DBSCAN"),
    "fpfh-ransac": ("`fpfh-ransac`", "fpfh-ransac", {}, "FCGF without SPN"),
    "sift-ransac": ("`sift-ransac`", "sift-ransac", {}, "SuperGlue + RANSAC"),
    "3dcor": ("`3dcor`", "3dcor", {}, "3DCor"),
    "3dcor-first": ("`3dcor` first checkpoint (`-O weights=cor3d_synth.pt`)", "3dcor",
                    {"weights": str(FIRST_WEIGHTS)}, "3DCor"),
    "3dcor-nospn": ("`3dcor -O no_spn=true`", "3dcor", {"no_spn": True}, "3DCor without SPN"),
}
#: the paper's Table 1, GraspNet novel objects (AUC %): row -> (ADD, ADD-S, IADD)
PAPER = {
    "ICP + DBSCAN": (5.6, 12.7, 5.9),
    "FCGF without SPN": (2.3, 15.3, 2.7),
    "FCGF + SPN": (11.5, 44.6, 13.1),
    "SuperGlue + RANSAC": (5.5, 7.6, 6.7),
    "3DCor without SPN": (3.8, 22.8, 4.4),
    "3DCor": (21.2, 50.3, 23.7),
}
METRICS = ("ADD", "ADD-S", "IADD")


# ---------------------------------------------------------------------- ground truth
def _instances(dataset, frame):
    """[(obj_id, R, t, visible mask)] of one frame (each object once)."""
    from u6d_bench.datasets.images import read_mask

    out = []
    for k, g in enumerate(dataset.gt(frame)):
        out.append((int(g.obj_id), np.asarray(g.R), np.asarray(g.t_m),
                    read_mask(frame, g.obj_id, instance=k)))
    return out


def _pixel_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b)) / union if union else 0.0


def _points_mask(points: np.ndarray, K: np.ndarray, shape) -> np.ndarray:
    """(H, W) bool: the pixels camera-frame points project to."""
    m = np.zeros(shape, dtype=bool)
    if len(points) == 0:
        return m
    u = np.rint(points[:, 0] * K[0, 0] / points[:, 2] + K[0, 2]).astype(int)
    v = np.rint(points[:, 1] * K[1, 1] / points[:, 2] + K[1, 2]).astype(int)
    ok = (u >= 0) & (u < shape[1]) & (v >= 0) & (v < shape[0])
    m[v[ok], u[ok]] = True
    return m


def inlier_ratio(src_model, dst_cam, R, t, spec, tol_m: float = INLIER_M) -> float:
    """Fraction of matches (model point -> camera point) the GT pose maps within ``tol_m``
    (the best over the object's symmetry elements for each match)."""
    from u6d_bench.baselines.cor3d.pairs import symmetry_elements, to_model_frame

    if len(src_model) == 0:
        return float("nan")
    dst_model = to_model_frame(dst_cam, R, t)
    Rs, ts = symmetry_elements(spec)
    best = np.full(len(src_model), np.inf)
    for Rk, tk in zip(Rs, ts):
        d = np.linalg.norm(src_model @ Rk.T + tk - dst_model, axis=1)
        best = np.minimum(best, d)
    return float(np.mean(best < tol_m))


# ---------------------------------------------------------------------- diagnostics
def diagnose(key, method, options, objects, bundle, dataset, tasks, seed=0):
    """Per-instance (segment IoU, match inlier ratio) of one method; NaN where n/a."""
    from u6d_bench.baselines.registry import load_estimator
    from u6d_bench.datasets.images import read_depth_m, read_rgb

    est = load_estimator(method, seed=seed, **options)
    est.setup(objects)
    specs = {k: bundle.objects[k].spec for k in bundle.objects}
    ious, ratios = [], []
    for task in tasks:
        frame = task.frame
        K = np.asarray(frame.K, dtype=np.float64)
        depth = read_depth_m(frame)
        rgb = read_rgb(frame) if frame.rgb_path is not None else None
        rng = est.frame_rng(frame)
        gts = [g for g in _instances(dataset, frame) if g[0] in objects]
        if method in ("dbscan-icp", "fpfh-ransac"):
            from u6d_bench.baselines.scene import scene_clusters

            clusters = scene_clusters(depth, K, est.scene, rng, None, est._plane_extent)
            masks = [_points_mask(raw, K, depth.shape) for _, raw in clusters]
            for obj_id, R, t, vis in gts:
                cand = [_pixel_iou(m, vis) for m in masks]
                ious.append(max(cand, default=0.0))
                if method == "fpfh-ransac" and cand:
                    src, dst = _fpfh_matches(est, clusters[int(np.argmax(cand))][0], obj_id)
                    ratios.append(inlier_ratio(src, dst, R, t, specs[obj_id]))
        elif method == "sift-ransac":
            s_des, s_pts = est._scene_features(rgb, depth, K)
            for obj_id, R, t, _ in gts:
                src, dst = _sift_matches(est, obj_id, s_des, s_pts)
                ratios.append(inlier_ratio(src, dst, R, t, specs[obj_id]))
        elif method == "3dcor":
            pred = est.predictor
            scene = pred.embed_scene(rgb, depth, K)
            for obj_id, R, t, vis in gts:
                emb = est.objects[obj_id]
                seg = pred.segment(emb, scene)
                seg_px = np.zeros(depth.shape, dtype=bool)
                on = seg[scene.cloud.inverse]
                seg_px[scene.pixels[on, 1], scene.pixels[on, 0]] = True
                if not options.get("no_spn"):
                    ious.append(_pixel_iou(seg_px, vis))
                src, dst = _cor3d_matches(pred, emb, scene, seg, rng)
                ratios.append(inlier_ratio(src, dst, R, t, specs[obj_id]))
    return ious, ratios


def _fpfh_matches(est, points, obj_id):
    """The FPFH matches ``feature_pose`` hands to PROSAC (model points, scene points)."""
    from u6d_bench.baselines.fpfh_ransac import fpfh
    from u6d_bench.baselines.scene import estimate_normals, voxel_downsample

    o = est.options
    mpts, _, mtree = est.features[obj_id]
    spts = voxel_downsample(points, o["feature_voxel_m"])
    if len(spts) < 10:
        return np.zeros((0, 3)), np.zeros((0, 3))
    snrm = estimate_normals(spts, o["normal_k"], viewpoint=np.zeros(3))
    sf = fpfh(spts, snrm, o["feature_radius"] * o["feature_voxel_m"])
    _, j = mtree.query(sf, k=2)
    return mpts[j[:, 0]], spts


def _sift_matches(est, obj_id, s_des, s_pts):
    """The pooled matches of the top templates (as ``pose_from_matches``)."""
    from u6d_bench.baselines.sift_ransac import match_mutual

    o = est.options
    tpl = est.templates[obj_id]
    per_view = []
    for v in range(tpl.n_views):
        sel = np.flatnonzero(tpl.view == v)
        if len(sel) < 2 or len(s_des) < 2:
            continue
        it, isc, _ = match_mutual(tpl.descriptors[sel], s_des, o["ratio"])
        if len(it):
            per_view.append((len(it), v, sel[it], isc))
    per_view.sort(key=lambda e: (-e[0], e[1]))
    top = per_view[: int(o["top_templates"])]
    if not top:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return (np.concatenate([tpl.model_points[e[2]] for e in top]),
            np.concatenate([s_pts[e[3]] for e in top]))


def _cor3d_matches(pred, obj, scene, seg_mask, rng):
    """The OSCN pairs 3dcor keeps for PROSAC (as ``Cor3DPredictor.estimate``)."""
    import torch

    o = pred.opt
    seg = np.nonzero(seg_mask)[0]
    if len(seg) < 3 or scene.feat is None:
        return np.zeros((0, 3)), np.zeros((0, 3))
    oi = rng.integers(0, len(obj.cloud), o.n_pairs)
    si = seg[rng.integers(0, len(seg), o.n_pairs)]
    with torch.no_grad():
        conf = torch.sigmoid(pred.net.pair_logits(obj.feat, scene.feat, torch.from_numpy(oi),
                                                  torch.from_numpy(si))).numpy()
    keep = np.nonzero(conf > o.confidence)[0]
    if len(keep) < o.min_matches:
        keep = np.argsort(-conf, kind="stable")[: o.min_matches]
    return obj.cloud.xyz[oi[keep]], scene.cloud.xyz[si[keep]]


# ---------------------------------------------------------------------- runs
def run_all(work: Path, scenes, frames, wanted, weights=None, preset="clutter", say=print):
    from u6d_bench.baselines.registry import list_estimators
    from u6d_bench.baselines.runner import merge_objects, plan_tasks, run_predictions
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.synth import make_synthetic
    from u6d_bench.evaluation import evaluate
    from u6d_bench.results import read_results

    synth = work / "clutter"
    say(f"u6d-bench synth --preset {preset} --seed 0 --objects novel"
        + (f" --scenes {scenes} --frames {frames}" if scenes else "") + f" -o {synth}")
    make_synthetic(synth, preset=preset, seed=0, object_set="novel", scenes=scenes,
                   frames=frames)
    dataset = open_dataset("synthetic", synth)
    bundle = build_bundle(dataset, work / "clutter.u6d", command=COMMAND)
    tasks = plan_tasks(bundle, dataset)
    objects = merge_objects(bundle.objects, dataset.objects())
    installed = list_estimators()
    scores, times, diag, notes = {}, {}, {}, []
    for key in wanted:
        _, method, options, _ = RUNS[key]
        if method == "3dcor" and weights and "weights" not in options:
            options = {**options, "weights": str(weights)}
        extras, missing = installed[method].status()
        if missing:
            notes.append(f"{key} left out: needs pip install 'u6d-bench[{','.join(extras)}]'")
            say(notes[-1])
            continue
        csv = work / f"{key}.csv"
        say(f"{key}: u6d-predict --method {method} "
            + " ".join(f"-O {k}={v}" for k, v in options.items()) + f" -> {csv}")
        run_predictions(method, objects, tasks, csv, seed=0, options=options,
                        bundle_sha256=bundle.sha256, overwrite=True)
        results = read_results(csv, bundle=bundle)
        scores[key] = evaluate(bundle, results, metrics=list(METRICS)).scores
        times[key] = _median_time(results)
        say(f"  IADD {cell(scores[key], 'IADD')}, {times[key]:.1f} s per frame; diagnostics ...")
        diag[key] = diagnose(key, method, options, objects, bundle, dataset, tasks)
    return scores, times, diag, notes, (len(tasks), len(bundle.gt))


def _mean(v) -> str:
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    return f"{v.mean():.3f}" if len(v) else "n/a"


def _share(v, thr=0.5) -> str:
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    return f"{np.count_nonzero(v > thr)} / {len(v)}" if len(v) else "n/a"


def render(scores, times, diag, notes, counts, subset, stamp, preset="clutter"):
    """The two blocks' markdown: (score table, diagnostics table)."""
    keys = [k for k in RUNS if k in scores]
    head = "| method | " + " | ".join(f"{m} ours | {m} paper" for m in METRICS) + \
        " | GT matched / missing | time per frame |"
    lines = [head, "|---|" + "---|" * (2 * len(METRICS) + 2)]
    for k in keys:
        label, _, _, paper_row = RUNS[k]
        paper = PAPER[paper_row]
        cells = []
        for i, m in enumerate(METRICS):
            cells += [cell(scores[k], m), f"{paper[i]:.1f}"]
        lines.append(f"| {label} (paper: {paper_row}) | " + " | ".join(cells)
                     + f" | {match_cell(scores[k])} | {times[k]:.1f} s |")
    frames, inst = counts
    table = "\n".join(lines) + (
        f"\n\n(`{preset}` preset, seed 0, novel objects, {subset}: {frames} frames, {inst} "
        "instances. Ours: AUC % pooled (mean per object), relative threshold 0.5 x box "
        "diagonal, as `u6d-eval --metrics ADD,ADD-S,IADD`; paper: Table 1, GraspNet novel "
        "objects. `fpfh-ransac` stands in the FCGF slot with DBSCAN clusters instead of an "
        f"SPN, so its paper column is \"FCGF without SPN\". Generated by `{COMMAND}`: {stamp}."
        " Times: median of the result file's `time` column, CPU, one thread; not "
        "deterministic.)" + "".join(f"\n\n({n}.)" for n in notes) + "\n")
    dl = ["| method | mean segment IoU | segments with IoU > 0.5 | mean match inlier ratio "
          "| instances with inlier ratio > 0.5 |", "|---|---|---|---|---|"]
    for k in keys:
        ious, ratios = diag[k]
        dl.append(f"| {RUNS[k][0]} | {_mean(ious)} | {_share(ious)} | {_mean(ratios)} | "
                  f"{_share(ratios)} |")
    dtext = "\n".join(dl) + (
        "\n\n(Same frames. Segment IoU: dbscan-icp / fpfh-ransac the best DBSCAN cluster "
        "per instance (an upper bound on their assignment), 3dcor the SPN segment after "
        "the paper's post-processing, against the visible mask, in pixels; sift-ransac and "
        "3dcor without SPN segment nothing. Match inlier ratio: the share of the matches "
        f"handed to PROSAC that the ground-truth pose maps within {INLIER_M * 100:.0f} cm "
        "(any symmetry element); dbscan-icp matches nothing (ICP). Generated with the "
        "table above.)\n")
    return table, dtext


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default="/tmp/u6d-clutter-table", help="work folder (replaced)")
    ap.add_argument("--full", action="store_true", help="the whole preset (20 x 10 frames)")
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--only", action="append", choices=sorted(RUNS), help="some methods only")
    ap.add_argument("--weights", help="3dcor checkpoint (default: the shipped one)")
    ap.add_argument("--preset", default="clutter",
                    help="synthetic preset (clutter-tiny: a quick check of this script)")
    ap.add_argument("--no-write", action="store_true", help="print the tables only")
    ap.add_argument("--check", action="store_true", help="compare with the docs, write nothing")
    args = ap.parse_args(argv)
    scenes, frames = (None, None) if args.full else (args.scenes, args.frames)
    subset = "the full preset" if args.full else (
        f"the first {args.scenes} scenes x {args.frames} frames (`--scenes {args.scenes} "
        f"--frames {args.frames}`; `--full` for all 20 x 10)")
    wanted = args.only or list(RUNS)
    t0, load0 = time.perf_counter(), _load()
    scores, times, diag, notes, counts = run_all(
        Path(args.dir), scenes, frames, wanted, args.weights, args.preset,
        say=lambda s: print(s, flush=True))
    stamp = (f"{time.strftime('%Y-%m-%d')}, {commit()}, on {machine()}; {load0} at the start, "
             f"{_load()} at the end; {time.perf_counter() - t0:.0f} s")
    table, dtext = render(scores, times, diag, notes, counts, subset, stamp, args.preset)
    print(table + "\n" + dtext)
    if args.no_write:
        return 0
    doc = DOC.read_text(encoding="utf-8")
    new = replace_block(replace_block(doc, "clutter-table", table), "clutter-diagnostics", dtext)
    if args.check:
        bad = disagreements(read_block(doc, "clutter-table"), table, {"time per frame"})
        print("\n".join(bad) if bad else "docs/baselines.md agrees with this run")
        return 1 if bad else 0
    DOC.write_text(new, encoding="utf-8")
    print(f"wrote the clutter blocks of {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
