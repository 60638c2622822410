"""Time `u6d-eval`'s work end to end, and the result-file parser alone.

1. End to end: a GraspNet-novel-sized split (30 scenes x 256 frames, ~26 objects with
   2000 evaluation points each, a mix of no / finite / continuous symmetry) with one
   estimate per GT instance (200,000 by default), written as a BOP19 CSV; then
   validate + parse, match, ADD + ADD-S + IADD + ACPD, AUC, scores.json, errors.csv and
   the plots, exactly what `u6d-eval results.csv --bundle B` does. Target < 150 s on
   2 cores (stretch 90 s).
2. Parsing: validate_file on a 10^6-row CSV (parse + every check). Target < 10 s.

    python benchmarks/bench_eval.py [--estimates 200000] [--parse-rows 1000000]
                                    [--points 2000] [--skip-e2e] [--skip-parse] [--ci 1000]
                                    [--per-gt 10]

``--per-gt K`` makes K estimates per GT instance (estimates / K instances): the
many-estimates-per-GT file whose pairing cost the key encoding addresses.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from u6d_bench.datasets.bundle import load_bundle, write_bundle
from u6d_bench.evaluation import evaluate, write_report
from u6d_bench.geometry.mesh import box_diagonal, diameter
from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis
from u6d_bench.records import GTTable, ImageTable, ObjectModel, ResultTable
from u6d_bench.results import validate_file, write_results
from u6d_bench.symmetry.spec import SymmetrySpec

K = np.array([[927.17, 0, 651.32], [0, 927.37, 349.62], [0, 0, 1.0]])


def objects(n_objects: int, n_points: int, rng) -> dict[int, ObjectModel]:
    """Ellipsoid-surface point sets; every 4th object a C2 box, every 5th a cylinder axis."""
    out = {}
    for k in range(n_objects):
        axes = 0.02 + 0.06 * rng.random(3)
        spec = SymmetrySpec.none()
        if k % 5 == 4:
            axes[1] = axes[0]
            spec = SymmetrySpec.continuous([0, 0, 1])
        elif k % 4 == 3:
            flip = np.eye(4)
            flip[:3, :3] = rotation_about_axis(np.array([0.0, 0, 1]), np.array(np.pi))
            spec = SymmetrySpec.finite([flip])
        v = rng.normal(size=(n_points, 3))
        pts = v / np.linalg.norm(v, axis=1, keepdims=True) * axes
        out[k] = ObjectModel(obj_id=k, name=f"obj{k:02d}", spec=spec, points=pts,
                             diameter_m=diameter(pts), box_diagonal_m=box_diagonal(pts))
    return out


def split(n_gt: int, n_objects: int, per_image: int, rng):
    n_images = -(-n_gt // per_image)
    scene = 160 + np.arange(n_images) // 256
    im = np.arange(n_images) % 256
    obj = np.concatenate([rng.choice(n_objects, per_image, replace=False)
                          for _ in range(n_images)])[:n_gt]
    img_of = np.repeat(np.arange(n_images), per_image)[:n_gt]
    t = np.stack([rng.uniform(-0.3, 0.3, n_gt), rng.uniform(-0.2, 0.2, n_gt),
                  rng.uniform(0.4, 1.2, n_gt)], 1)
    gt = GTTable(scene_id=scene[img_of], im_id=im[img_of], obj_id=obj.astype(np.int64),
                 R=random_rotations(n_gt, rng), t_m=t, visib_fract=rng.uniform(0, 1, n_gt))
    images = ImageTable(scene_id=scene, im_id=im, K=np.repeat(K[None], n_images, 0),
                        width=np.full(n_images, 1280), height=np.full(n_images, 720))
    return gt, images


def estimates(gt: GTTable, rng) -> ResultTable:
    """GT perturbed by ~2 degrees and ~8 mm; 5 % missing, replaced by far-off guesses."""
    n = len(gt)
    axis = rng.normal(size=(n, 3))
    dR = rotation_about_axis(axis / np.linalg.norm(axis, axis=1, keepdims=True),
                             np.radians(rng.normal(0, 2, n)))
    t = gt.t_m + rng.normal(0, 0.008, (n, 3))
    bad = rng.random(n) < 0.05
    t[bad] += rng.normal(0, 0.1, (bad.sum(), 3))
    time_s = np.full(n, 0.05)
    return ResultTable(scene_id=gt.scene_id, im_id=gt.im_id, obj_id=gt.obj_id,
                       score=rng.random(n), R=np.einsum("nij,njk->nik", gt.R, dR), t_m=t,
                       time_s=time_s, line=np.zeros(n, np.int64))


def bench_e2e(args, tmp: Path) -> None:
    rng = np.random.default_rng(0)
    objs = objects(args.objects, args.points, rng)
    gt, images = split(args.estimates // args.per_gt, args.objects, 10, rng)
    bundle_path = write_bundle(tmp / "bench.u6d", objects=objs, gt=gt, images=images,
                               manifest={"split": "bench", "source": "synthetic"})
    parts = [estimates(gt, rng) for _ in range(args.per_gt)]
    est = parts[0] if len(parts) == 1 else ResultTable(
        **{f: np.concatenate([getattr(p, f) for p in parts])
           for f in ("scene_id", "im_id", "obj_id", "score", "R", "t_m", "time_s", "line")})
    csv = write_results(tmp / "results.csv", est)
    print(f"end to end: {len(gt)} GT, {len(est)} estimates, {args.objects} objects x "
          f"{args.points} points, metrics ADD ADD-S IADD ACPD")
    c0 = time.process_time()
    t0 = time.perf_counter()
    bundle = load_bundle(bundle_path)
    t1 = time.perf_counter()
    report = validate_file(csv, bundle=bundle)
    assert report.ok, report.format(5)
    t2 = time.perf_counter()
    ev = evaluate(bundle, report.table, metrics=["ADD", "ADD-S", "IADD", "ACPD"])
    t3 = time.perf_counter()
    write_report(ev, tmp / "out", plots=True)
    t4 = time.perf_counter()
    print(f"  load bundle      {t1 - t0:7.2f} s")
    print(f"  validate + parse {t2 - t1:7.2f} s")
    print(f"  match + metrics  {t3 - t2:7.2f} s")
    for k, v in ev.timings.items():
        if k != "total":
            print(f"    {k:14s} {v:7.2f} s")
    print(f"  report + plots   {t4 - t3:7.2f} s")
    print(f"  TOTAL            {t4 - t0:7.2f} s wall, {time.process_time() - c0:.2f} s CPU"
          "   (target < 150 s, stretch < 90 s)")
    for name, e in ev.scores["metrics"].items():
        print(f"  {name:6s} AUC pooled {e['auc_pooled']:.2f}")
    if args.ci:
        from u6d_bench.evaluation.bootstrap import (
            attach_intervals,
            paired_test,
            resample_images,
            resolve_block_lengths,
        )

        cpu_run = time.process_time() - c0
        t5, c5 = time.perf_counter(), time.process_time()
        # as u6d-eval --ci: every interval, per object too
        res = resample_images(bundle.gt.scene_id, bundle.gt.im_id, args.ci, seed=0,
                              unit=args.ci_unit)
        res = resolve_block_lengths(res, ev)
        reps = attach_intervals(ev, res)
        ci = ev.scores["confidence_intervals"]
        t6, c6 = time.perf_counter(), time.process_time()
        paired_test(reps, reps, res)
        t7 = time.perf_counter()
        add = ci["intervals"]["ADD"]["auc_pooled"]
        print(f"  --ci {args.ci_unit} ({args.ci} resamples of {res.n_images} images, "
              f"{sum(len(v) for g in ci.get('per_object', {}).values() for v in g.values())} "
              f"per-object intervals) {t6 - t5:7.2f} s wall "
              f"= {100 * (t6 - t5) / (t4 - t0):.1f} % of the run's wall time, {c6 - c5:.2f} s "
              f"CPU = {100 * (c6 - c5) / cpu_run:.1f} % of its CPU time (target < 20 %)")
        print(f"  ADD AUC pooled 95 % interval [{add['low']:.2f}, {add['high']:.2f}]")
        print(f"  paired test (a second file's resamples + differences) {t7 - t6:7.2f} s")


def bench_parse(args, tmp: Path) -> None:
    rng = np.random.default_rng(1)
    n = args.parse_rows
    im = np.arange(n) // 10
    t = ResultTable(scene_id=160 + im // 256, im_id=im % 256, obj_id=np.arange(n) % 10,
                    score=rng.random(n), R=random_rotations(n, rng),
                    t_m=rng.normal(0, 0.2, (n, 3)) + [0, 0, 0.8], time_s=np.full(n, 0.05),
                    line=np.zeros(n, np.int64))
    csv = write_results(tmp / "big.csv", t)
    size = os.path.getsize(csv) / 1e6
    c0 = time.process_time()
    t0 = time.perf_counter()
    report = validate_file(csv)
    t1 = time.perf_counter()
    c1 = time.process_time()
    assert report.ok and len(report.table) == n
    print(f"parse + validate {n} rows ({size:.0f} MB): {t1 - t0:.2f} s wall, "
          f"{c1 - c0:.2f} s CPU   (target < 10 s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimates", type=int, default=200_000)
    ap.add_argument("--parse-rows", type=int, default=1_000_000)
    ap.add_argument("--objects", type=int, default=26)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--ci", type=int, default=0, metavar="B",
                    help="also time u6d-eval --ci with B resamples (e.g. 1000)")
    ap.add_argument("--ci-unit", default="image",
                    help="the --ci unit to time (image, scene, block:N, block:auto, sn)")
    ap.add_argument("--per-gt", type=int, default=1, metavar="K",
                    help="estimates per GT instance (default 1)")
    ap.add_argument("--skip-e2e", action="store_true")
    ap.add_argument("--skip-parse", action="store_true")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}  load average: {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="u6d-bench-eval-") as d:
        if not args.skip_parse:
            bench_parse(args, Path(d))
        if not args.skip_e2e:
            bench_e2e(args, Path(d))


if __name__ == "__main__":
    main()
