"""Segmentation AP of the baselines' 2D stage beside their pose AUC (docs/baselines.md).

    python benchmarks/bench_segm_baselines.py [--dir DIR] [--methods dbscan-icp,3dcor]

On the frames of the clutter table of docs/baselines.md (``clutter`` preset, seed 0,
novel objects, the first ``--scenes 4`` scenes x ``--frames 2``: what
``benchmarks/make_clutter_table.py`` renders), each method runs with ``--masks-out``;
its masks are scored like ``u6d-eval masks.json --coco segm`` (BOP's COCO AP over the
visible masks) and its poses like ``u6d-eval --metrics ADD,ADD-S,IADD``. Prints a
markdown table with the machine and load average.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", help="work folder (default: a temporary one)")
    ap.add_argument("--methods", default="dbscan-icp,3dcor")
    ap.add_argument("--preset", default="clutter")
    ap.add_argument("--scenes", type=int, default=4, help="0: every scene of the preset")
    ap.add_argument("--frames", type=int, default=2, help="0: every frame of a scene")
    args = ap.parse_args()

    from u6d_bench.baselines.runner import merge_objects, plan_tasks, run_predictions
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.synth import make_synthetic
    from u6d_bench.evaluation import evaluate_file
    from u6d_bench.evaluation.coco import evaluate_coco_file

    work = Path(args.dir or tempfile.mkdtemp(prefix="segm-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    tree = work / "synth"
    if not (tree / "u6d_synth.json").is_file():
        make_synthetic(tree, preset=args.preset, seed=0, object_set="novel",
                       scenes=args.scenes or None, frames=args.frames or None)
    ds = open_dataset("synthetic", tree)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bundle = build_bundle(ds, work / "synthetic.u6d")
    tasks = plan_tasks(bundle, ds)
    objects = merge_objects(bundle.objects, ds.objects())
    rows = []
    for method in [m for m in args.methods.split(",") if m]:
        csv, masks = work / f"{method}.csv", work / f"{method}_synthetic-test.json"
        run_predictions(method, objects, tasks, csv, seed=0, bundle_sha256=bundle.sha256,
                        overwrite=True, masks_out=masks)
        _, seg = evaluate_coco_file(masks, bundle, "segm")
        _, box = evaluate_coco_file(masks, bundle, "bbox")
        ev = evaluate_file(csv, bundle, metrics=["ADD", "ADD-S", "IADD"])
        rows.append((method, seg, box, ev.scores["metrics"]))
        print(f"{method}: segm AP {seg['AP']:.4f}", file=sys.stderr)
    print("| method | segm AP | AP50 | AP75 | AR100 | bbox AP (amodal) | ADD AUC | ADD-S AUC "
          "| IADD AUC |")
    print("|---|---|---|---|---|---|---|---|---|")
    for method, seg, box, metrics in rows:
        print(f"| `{method}` | {100 * seg['AP']:.2f} | {100 * seg['AP50']:.2f} | "
              f"{100 * seg['AP75']:.2f} | {100 * seg['AR100']:.2f} | {100 * box['AP']:.2f} | "
              f"{metrics['ADD']['auc_pooled']:.2f} | {metrics['ADD-S']['auc_pooled']:.2f} | "
              f"{metrics['IADD']['auc_pooled']:.2f} |")
    cpu = platform.processor() or platform.machine()
    print(f"\n({len(tasks)} frames, {len(bundle.gt)} instances; {cpu}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}; "
          f"load average {load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f} at the start, "
          f"{os.getloadavg()[0]:.1f} at the end; {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
