"""`u6d-bench demo`: the whole pipeline on a tiny synthetic benchmark made on the spot.

The pipeline is :func:`u6d_bench.workflows.demo.run_demo` (re-exported here, its old
home); this module only parses the options and prints.
"""

from __future__ import annotations

import time

import click

from u6d_bench.cli._common import friendly_errors
from u6d_bench.workflows.demo import BANNER, run_demo

__all__ = ["BANNER", "demo", "run_demo"]


@click.command("demo")
@click.option(
    "-o",
    "--out",
    "out_dir",
    default="u6d-demo",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Folder for the synthetic data, bundle, results and report (replaced).",
)
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of data and method.")
@click.option(
    "--preset",
    default="clutter-tiny",
    show_default=True,
    help="Synthetic preset (clutter-tiny: 3 scenes x 4 frames, piles of 8-12 objects "
    "drawn, capped at the 10 novel objects: 10 in each pile at seed 0, "
    "settled by MuJoCo where the physics extra is installed; tiny: 4-6 separated objects, "
    "far easier; small and clutter take much longer).",
)
@click.option("--method", default="dbscan-icp", show_default=True, help="Estimator to run.")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1))
@click.option("--no-plots", is_flag=True, help="Skip the PNG plots.")
@click.option("-q", "--quiet", is_flag=True, help="Only the final table.")
@friendly_errors
def demo(out_dir, seed, preset, method, workers, no_plots, quiet):
    """Make a small cluttered synthetic benchmark, run a baseline on it, and score it.

    One command on a fresh install: generates the synthetic benchmark (novel objects),
    builds its bundle, runs dbscan-icp (numpy/scipy only), evaluates it like u6d-eval,
    and prints the score table and where the plots are. The numbers describe this
    synthetic benchmark only: they are not the paper's.
    """
    from u6d_bench.evaluation.report import format_table

    t0 = time.perf_counter()
    say = (lambda line: None) if quiet else (lambda line: click.echo(line, err=True))
    res = run_demo(
        out_dir,
        preset=preset,
        seed=seed,
        method=method,
        workers=workers,
        plots=not no_plots,
        say=say,
    )
    click.echo("")
    click.echo(res["banner"])
    click.echo("")
    click.echo(format_table(res["scores"]))
    click.echo("")
    for name, path in res["paths"].items():
        click.echo(f"{name:>10}: {path}")
    per = res["seconds_per_frame"]
    click.echo(
        f"\n{method}: {per:.2f} s per frame; demo took {time.perf_counter() - t0:.0f} s "
        "(AUC in %, higher is better; scores.json has every number)"
    )
