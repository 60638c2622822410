"""`u6d-predict`: run a pose estimator over a split and write the benchmark's result CSV."""

from __future__ import annotations

import shlex
import sys
import time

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
@click.option("--masks-out", type=click.Path(dir_okay=False),
              help="Also write the method's 2D stage (its segments) as BOP COCO result JSON "
                   "(score with u6d-eval --coco segm); dbscan-icp and 3dcor have one.")
@click.option("--overwrite", is_flag=True, help="Replace an existing result file.")
@click.option("--data-dir", type=click.Path(file_okay=False), help="Bundle registry ($U6D_DATA).")
@click.option(
    "--progress/--no-progress",
    default=True,
    help="Show progress on stderr: a bar in a terminal, else a line every 10 % of the "
    "frames or 30 s (done / total, rate, ETA).",
)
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
    masks_out,
    overwrite,
    data_dir,
    progress,
    list_,
):
    """Estimate object poses in every frame of a split and write the result CSV.

    The frames are those of the split's bundle (u6d-bench build / register); the images
    are read from --data. Each image's rows are written whole, with the image's time in
    seconds, and the run can be resumed: rerun the same command after an interruption
    and finished images are skipped (Ctrl-C prints how many are saved and the command
    that resumes). A rerun with other settings is refused, naming the settings that differ.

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
    err = click.get_text_stream("stderr")
    if not progress:
        reporter = _NoBar()
    elif err.isatty():
        reporter = click.progressbar(length=len(tasks), label="frames", file=err)
    else:  # a log file or a pipe: a line every 10 % of the frames or 30 s
        reporter = LineProgress(len(tasks), lambda line: click.echo(line, err=True))
    resume = resume_command(
        method=method, kind=kind, root=root, split=split, bundle=bundle, camera=camera,
        output=output, seed=seed, options=options, limit=limit, workers=workers,
        scheduler=scheduler, masks=masks, data_dir=data_dir, progress=progress,
        masks_out=masks_out,
    )  # fmt: skip
    try:
        with reporter as pb:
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
                resumed=getattr(pb, "resumed", None),
                masks_out=masks_out,
            )
    except KeyboardInterrupt:
        from u6d_bench.baselines.runner import saved_images

        click.echo(
            f"\ninterrupted: {saved_images(output)} of {len(tasks)} images are saved in "
            f"{output} (an image being written when stopped is redone).\n"
            f"resume with:  {resume}",
            err=True,
        )
        sys.exit(130)
    per = summary.seconds_per_image
    click.echo(
        f"wrote {summary.rows_written} estimates for {summary.images_run} frames"
        f" ({summary.images_skipped} already done) to {summary.output}"
        + (f"; {per:.2f} s per frame" if per == per else ""),
        err=True,
    )
    if masks_out:
        click.echo(f"wrote the 2D stage (segments as COCO masks) to {masks_out}", err=True)


def resume_command(**a) -> str:
    """The command line that resumes this run (the same settings, never ``--overwrite``)."""
    cmd = ["u6d-predict", "--method", a["method"]]
    if a["kind"]:
        cmd += ["--dataset", a["kind"]]
    cmd += ["--data", str(a["root"])]
    cmd += ["--bundle", str(a["bundle"])] if a["bundle"] else ["--split", a["split"]]
    for flag, key in (("--camera", "camera"), ("--scheduler", "scheduler")):
        if a[key]:
            cmd += [flag, str(a[key])]
    if a["data_dir"] and not a["bundle"]:
        cmd += ["--data-dir", str(a["data_dir"])]
    cmd += ["-o", str(a["output"])]
    if a["seed"] != 0:
        cmd += ["--seed", str(a["seed"])]
    for o in a["options"]:
        cmd += ["-O", o]
    if a["limit"]:
        cmd += ["--limit", str(a["limit"])]
    if a["workers"] != 1:
        cmd += ["--workers", str(a["workers"])]
    if a["masks"]:
        cmd.append("--masks")
    if a.get("masks_out"):
        cmd += ["--masks-out", str(a["masks_out"])]
    if not a["progress"]:
        cmd.append("--no-progress")
    return shlex.join(cmd)


class LineProgress:
    """Progress as plain lines (for logs and pipes, where a bar shows nothing until the
    end): frames done / total, rate and ETA, every ``every`` frames or ``seconds``.

    Parameters
    ----------
    total : int
        Frames of the run (resumed ones included).
    say : callable
        Receives each line.
    every : int, optional
        Frames between lines (default: a tenth of ``total``, at least 1).
    seconds : float
        Longest wait between lines while frames finish.
    clock : callable
        Seconds (``time.monotonic``).
    """

    def __init__(self, total, say, every=None, seconds=30.0, clock=time.monotonic):
        self.total, self.say, self.clock = int(total), say, clock
        self.every = max(1, self.total // 10) if every is None else max(1, int(every))
        self.seconds = float(seconds)
        self.done = self.skipped = self.run = 0
        self.t0 = self.last_t = clock()
        self.last_n = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None and self.done > self.last_n:
            self._line()
        return False

    def resumed(self, n: int) -> None:
        """``n`` frames were already done by an earlier run (they are not timed)."""
        self.skipped += int(n)
        self.done += int(n)
        if n:
            self.say(f"frames {self.done}/{self.total}: {n} already done, resuming")
        self.t0 = self.last_t = self.clock()
        self.last_n = self.done

    def update(self, n: int) -> None:
        self.done += int(n)
        self.run += int(n)
        now = self.clock()
        if (
            self.done - self.last_n >= self.every
            or now - self.last_t >= self.seconds
            or self.done >= self.total
        ):
            self._line(now)

    def _line(self, now=None) -> None:
        now = self.clock() if now is None else now
        elapsed = max(now - self.t0, 1e-9)
        rate = self.run / elapsed
        left = self.total - self.done
        eta = _duration(left / rate) if rate > 0 else "?"
        pct = 100.0 * self.done / self.total if self.total else 100.0
        self.say(
            f"frames {self.done}/{self.total} ({pct:.0f} %), {rate:.3g} frames/s, "
            f"elapsed {_duration(elapsed)}, ETA {eta}"
        )
        self.last_t, self.last_n = now, self.done


def _duration(s: float) -> str:
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class _NoBar:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n):
        pass


if __name__ == "__main__":
    main()
