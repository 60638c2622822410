"""The demo: the whole pipeline on a tiny synthetic benchmark made on the spot.

make_synthetic (tiny preset, novel objects) -> build_bundle -> u6d-predict's runner with
dbscan-icp -> evaluate -> report. Core dependencies only; a couple of minutes on 2 cores.
It lives above datasets, baselines and evaluation (the layers it joins); ``u6d-bench
demo`` (:mod:`u6d_bench.cli.demo`) calls it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

BANNER = (
    "This is a SYNTHETIC benchmark generated on the spot (preset {preset}, seed {seed}, "
    "novel objects): {frames} frames, {instances} object instances. Its scores show that "
    "the toolkit works end to end; they are NOT the paper's numbers and say little about "
    "real data."
)


def run_demo(
    out_dir: str | Path,
    *,
    preset: str = "tiny",
    seed: int = 0,
    method: str = "dbscan-icp",
    workers: int = 1,
    plots: bool = True,
    scenes: int | None = None,
    frames: int | None = None,
    say: Callable[[str], None] = print,
) -> dict:
    """Run the demo into ``out_dir``; return the scores, report paths and timings.

    Parameters
    ----------
    out_dir : path
        Folder for everything: ``synth/`` (the BOP tree), ``synthetic-<preset>.u6d``,
        ``<method>.csv`` (+ ``.progress``), ``report/`` (scores.json, errors.csv, plots).
        An earlier demo there is replaced.
    preset, seed : the synthetic benchmark's (``u6d-bench synth``).
    method : str
        Estimator (default the core-only ``dbscan-icp``).
    workers : int
        Local processes for the estimation.
    scenes, frames : int, optional
        Override the preset's scene count and frames per scene (smaller = faster).
    say : callable
        Where progress lines go.

    Returns
    -------
    dict with ``scores`` (the scores.json content), ``paths`` (name -> Path),
    ``seconds`` (per stage) and ``banner``.
    """
    from u6d_bench.baselines.runner import merge_objects, plan_tasks, run_predictions
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.synth import make_synthetic
    from u6d_bench.evaluation import evaluate_file, write_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}

    t = time.perf_counter()
    say(f"[1/4] generating the synthetic benchmark ({preset}, seed {seed}) in {out / 'synth'}")
    tree = make_synthetic(
        out / "synth", preset=preset, seed=seed, object_set="novel", scenes=scenes, frames=frames
    )
    seconds["synthesize"] = time.perf_counter() - t

    t = time.perf_counter()
    bundle_path = out / f"synthetic-{preset}.u6d"
    say(f"[2/4] building its bundle {bundle_path}")
    dataset = open_dataset("synthetic", tree)
    bundle = build_bundle(dataset, bundle_path, command="u6d-bench demo")
    seconds["bundle"] = time.perf_counter() - t

    t = time.perf_counter()
    csv = out / f"{method}.csv"
    tasks = plan_tasks(bundle, dataset)
    say(f"[3/4] running {method} on {len(tasks)} frames -> {csv}")
    done = [0]

    def tick(n):
        done[0] += n
        say(f"      frame {done[0]}/{len(tasks)}")

    summary = run_predictions(
        method,
        merge_objects(bundle.objects, dataset.objects()),
        tasks,
        csv,
        seed=seed,
        bundle_sha256=bundle.sha256,
        workers=workers,
        overwrite=True,
        progress=tick,
    )
    seconds["predict"] = time.perf_counter() - t

    t = time.perf_counter()
    say("[4/4] evaluating")
    evaluation = evaluate_file(csv, bundle)  # validates, and records the file in `results`
    paths = write_report(evaluation, out / "report", plots=plots)
    seconds["evaluate"] = time.perf_counter() - t
    paths = {"bundle": bundle_path, "results": csv, **paths}
    banner = BANNER.format(preset=preset, seed=seed, frames=len(tasks), instances=len(bundle.gt))
    return {
        "scores": evaluation.scores,
        "paths": paths,
        "seconds": seconds,
        "seconds_per_frame": summary.seconds_per_image,
        "banner": banner,
    }
