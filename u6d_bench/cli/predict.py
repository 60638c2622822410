"""`u6d-predict`: run a pose estimator over a split and write the benchmark's result CSV."""

from __future__ import annotations

import click

from u6d_bench.cli._common import friendly_errors, version_option
from u6d_bench.errors import U6DError


def _parse_options(pairs: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for p in pairs:
        key, sep, value = p.partition("=")
        if not sep or not key.strip():
            raise U6DError(f"option {p!r} is not KEY=VALUE", hint="e.g. -O voxel_m=0.004")
        out[key.strip()] = value.strip()
    return out


def list_methods() -> list[tuple[str, str, str, str]]:
    """(name, source, extras, status) of every installed method."""
    from u6d_bench.baselines.registry import list_estimators

    rows = []
    for name, info in list_estimators().items():
        try:
            extras, missing = info.status()
        except U6DError as e:
            rows.append((name, info.source, "-", f"broken: {e.message}"))
            continue
        extra = ",".join(extras) or "-"
        if missing:
            fix = (
                f"pip install 'u6d-bench[{extra}]'"
                if extras
                else "pip install " + " ".join(missing)
            )
            status = f"needs {', '.join(missing)}: {fix}"
        else:
            status = "ready"
        rows.append((name, info.source, extra, status))
    return rows


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option("u6d-predict")
@click.option("--method", "-m", metavar="NAME", help="Estimator name (see --list).")
@click.option(
    "--dataset",
    "kind",
    metavar="KIND",
    help="Layout of --data: graspnet, ycbv, bop or synthetic (default: the bundle's).",
)
@click.option(
    "--data",
    "root",
    type=click.Path(file_okay=False, path_type=str),
    help="Dataset root folder (where the images are).",
)
@click.option("--split", metavar="NAME", help="Registered split whose bundle lists the frames.")
@click.option(
    "--bundle",
    type=click.Path(dir_okay=False, exists=True, path_type=str),
    help="A bundle file instead of the registered one of --split.",
)
@click.option("--camera", metavar="NAME", help="Camera (default: the bundle's).")
@click.option(
    "-o", "--output", type=click.Path(dir_okay=False, path_type=str), help="Result CSV to write."
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the estimator.")
@click.option(
    "-O",
    "--option",
    "options",
    multiple=True,
    metavar="KEY=VALUE",
    help="Estimator option (repeatable); see docs/baselines.md.",
)
@click.option("--limit", type=click.IntRange(min=1), help="Only the first N frames.")
@click.option(
    "--workers", type=click.IntRange(min=1), default=1, show_default=True, help="Local processes."
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Dask scheduler (tcp://host:8786) to spread frames over; needs u6d-bench[dask].",
)
@click.option("--masks", is_flag=True, help="Give the estimator the dataset's instance masks.")
@click.option("--overwrite", is_flag=True, help="Replace an existing result file.")
@click.option("--data-dir", type=click.Path(file_okay=False), help="Bundle registry ($U6D_DATA).")
@click.option("--progress/--no-progress", default=True, help="Show a progress bar on stderr.")
@click.option("--list", "list_", is_flag=True, help="List installed methods and their extras.")
@friendly_errors
def main(
    method,
    kind,
    root,
    split,
    bundle,
    camera,
    output,
    seed,
    options,
    limit,
    workers,
    scheduler,
    masks,
    overwrite,
    data_dir,
    progress,
    list_,
):
    """Estimate object poses in every frame of a split and write the result CSV.

    The frames are those of the split's bundle (u6d-bench build / register); the images
    are read from --data. Each image's rows are written whole, with the image's time in
    seconds, and the run can be resumed: rerun the same command after an interruption
    and finished images are skipped.

    \b
    Example:
      u6d-predict --method dbscan-icp --dataset graspnet --data /data/graspnet \\
                  --split novel -o results.csv --workers 2
    """
    if list_:
        rows = list_methods()
        widths = [
            max(len(r[i]) for r in rows + [("method", "from", "extras", "")]) for i in (0, 1, 2)
        ]
        click.echo(
            f"{'method':<{widths[0]}}  {'from':<{widths[1]}}  {'extras':<{widths[2]}}  status"
        )
        for name, src, extra, status in rows:
            click.echo(f"{name:<{widths[0]}}  {src:<{widths[1]}}  {extra:<{widths[2]}}  {status}")
        return
    from u6d_bench.baselines.runner import merge_objects, plan_tasks, run_predictions
    from u6d_bench.datasets import find_bundle, load_bundle
    from u6d_bench.datasets.base import open_dataset

    missing = [n for n, v in (("--method", method), ("--data", root), ("-o", output)) if not v]
    if not split and not bundle:
        missing.append("--split (or --bundle)")
    if missing:
        raise U6DError(f"missing {', '.join(missing)}", hint="see u6d-predict --help")
    from u6d_bench.baselines.registry import load_estimator

    load_estimator(method, seed=seed, **_parse_options(options))  # bad name/options: fail now
    b = load_bundle(bundle if bundle else find_bundle(split, data_dir))
    if split and b.split != split:
        raise U6DError(f"bundle is of split {b.split!r}, not {split!r}", path=b.path)
    kind = kind or b.source
    if b.source and kind != b.source:
        raise U6DError(
            f"the bundle was built from a {b.source} dataset, not {kind}",
            path=b.path,
            hint=f"use --dataset {b.source}",
        )
    ds = open_dataset(
        kind,
        root,
        split=b.manifest.get("source_split") or None,
        camera=camera or b.camera or None,
        scenes=sorted(set(b.images.scene_id.tolist())),  # the bundle may be a subset
    )
    tasks = plan_tasks(b, ds, masks=masks, limit=limit)
    objects = merge_objects(b.objects, ds.objects())
    click.echo(
        f"u6d-predict: {method} on {len(tasks)} frames of split {b.split!r} -> {output}", err=True
    )
    bar = click.progressbar(length=len(tasks), label="frames", file=click.get_text_stream("stderr"))
    with bar if progress else _NoBar() as pb:
        summary = run_predictions(
            method,
            objects,
            tasks,
            output,
            seed=seed,
            options=_parse_options(options),
            bundle_sha256=b.sha256,
            masks=masks,
            workers=workers,
            scheduler=scheduler,
            overwrite=overwrite,
            progress=pb.update,
        )
    per = summary.seconds_per_image
    click.echo(
        f"wrote {summary.rows_written} estimates for {summary.images_run} frames"
        f" ({summary.images_skipped} already done) to {summary.output}"
        + (f"; {per:.2f} s per frame" if per == per else ""),
        err=True,
    )


class _NoBar:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n):
        pass


if __name__ == "__main__":
    main()
