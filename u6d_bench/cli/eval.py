"""`u6d-eval`: score result files against a split (validate, match, metrics, AUC, report)."""

from __future__ import annotations

import sys
import textwrap
from contextlib import ExitStack
from pathlib import Path

import click

from u6d_bench.cli._common import friendly_errors, version_option
from u6d_bench.cli._metrics_option import MetricsOption

#: From this many rows on, `u6d-eval` suggests the compiled kernels when numba is missing.
LARGE_JOB_ROWS = 10_000


def _stem(path: Path) -> str:
    from u6d_bench.evaluation.compare import file_stem

    return file_stem(path)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option("u6d-eval")
@click.argument("results", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--split", help="Registered split to score against (e.g. novel).")
@click.option("--bundle", type=click.Path(dir_okay=False),
              help="Bundle file to score against (overrides --split).")
@click.option("--metrics", cls=MetricsOption, show_default=True,
              help="From the metric catalogue (see u6d_bench.cli._metrics_option).")
@click.option("--auc", "auc_kind", type=click.Choice(["relative", "absolute"]),
              default="relative", show_default=True,
              help="relative: per-object threshold (0.5 x box diagonal, the paper's); "
                   "absolute: the YCB-V toolbox's VOCap with --max-threshold.")
@click.option("--max-threshold", type=float, default=0.1, show_default=True,
              help="Absolute AUC threshold in metres.")
@click.option("--threshold", "threshold_kind", type=click.Choice(["box_diagonal", "diameter"]),
              default="box_diagonal", show_default=True,
              help="What the relative threshold is a fraction of.")
@click.option("--factor", type=float, default=0.5, show_default=True,
              help="Relative threshold = factor x --threshold.")
@click.option("--bop19", is_flag=True,
              help="Also run BOP19 exactly as the BOP toolkit's eval_bop19_pose.py "
                   "(AR_VSD, AR_MSSD, AR_MSPD and their mean; needs a bundle built from a "
                   "BOP tree, and depth for VSD: a bundle built --with-depth, or --data).")
@click.option("--data", "data_root", type=click.Path(file_okay=False),
              help="BOP tree to read depth images and meshes from for VSD (instead of the "
                   "bundle's).")
@click.option("--no-vsd", is_flag=True,
              help="--bop19 without AR_VSD (no depth needed; the overall AR is then not "
                   "computed).")
@click.option("--bop24", is_flag=True,
              help="Also run BOP24 6D detection exactly as eval_bop24_pose.py (mAPs).")
@click.option("--continuous-steps", type=int, default=None,
              help="Sample continuous symmetries at N angles for ACPD/MCPD.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False),
              help="Output folder (default: <results>_eval/ next to each CSV).")
@click.option("--skip-invalid-rows", is_flag=True,
              help="Drop invalid rows (and say how many) instead of refusing the file.")
@click.option("--no-plots", is_flag=True,
              help="Skip the plots (and remove those of an earlier run in the folder).")
@click.option("--table", "table_format", type=click.Choice(["latex", "markdown", "csv"]),
              default=None,
              help="Also write the headline table (table.EXT; several files: "
                   "comparison_table.EXT) and the per-object table (per_object_table.EXT) "
                   "in --out: percent, intervals in the cells with --ci.")
@click.option("--figure-format", type=click.Choice(["png", "pdf", "svg"]), default="png",
              show_default=True, help="File format of the figures.")
@click.option("--dpi", type=click.IntRange(min=30, max=1200), default=150, show_default=True,
              help="Resolution of PNG figures (and of raster parts of PDF/SVG).")
@click.option("--label", "label_opts", multiple=True, metavar="NAME",
              help="Name of each file in tables and plots, once per file in order "
                   "(default: a short unique name, the method of a BOP file name).")
@click.option("--units-ok", is_flag=True,
              help="Score files whose translations look like another unit than mm.")
@click.option("--ci", is_flag=True,
              help="95 % bootstrap intervals for every AUC, recall, AR and AP; with several "
                   "files also a paired test of each against the first (Holm-adjusted).")
@click.option("--ci-unit", default=None, metavar="image|scene|block:N|block:auto|sn",
              help="What --ci resamples: images, whole scenes, or blocks of N consecutive "
                   "frames within each scene (circular block bootstrap; block:auto, or "
                   "block, chooses each scene's length from the data, Politis-White); sn: "
                   "self-normalized intervals over the frames in order, which keep their "
                   "coverage under strong frame-to-frame correlation (docs/evaluation.md "
                   "section 8). Default: per split (sn for video-like test sets such as "
                   "LM-O and YCB-V, scene "
                   "for GraspNet or many scenes, image when every image is its own "
                   "scene); the unit and its reason are printed with the intervals.")
@click.option("--ci-resamples", type=click.IntRange(min=10), default=1000, show_default=True,
              help="Bootstrap resamples for --ci.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the bootstrap resamples (--ci).")
@click.option("--coco", "coco_task", type=click.Choice(["segm", "bbox"]),
              help="Score BOP's COCO result JSON (2D segmentation or detection) as the "
                   "toolkit's eval_bop22_coco.py (AP, AP50, ..., AR_large, per-object AP; "
                   "needs pycocotools and a bundle with masks).")
@click.option("--bbox-type", type=click.Choice(["amodal", "modal"]), default="amodal",
              show_default=True, help="--coco bbox: GT boxes of the full (amodal) or the "
                                      "visible (modal) mask, as the toolkit's --bbox_type.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
@click.option("--json", "as_json", is_flag=True, help="Print scores.json to stdout.")
@friendly_errors
def main(results, split, bundle, metrics, auc_kind, max_threshold, threshold_kind, factor,
         bop19, data_root, no_vsd, bop24, continuous_steps, out_dir, skip_invalid_rows,
         no_plots, table_format, figure_format, dpi, label_opts, units_ok, ci, ci_unit,
         ci_resamples, seed, coco_task, bbox_type, quiet, as_json):
    """Score BOP19 result files (scene_id,im_id,obj_id,score,R,t,time; t in mm).

    Each file is validated first; a file with errors is refused (listing them) unless
    --skip-invalid-rows; one whose t looks like cm (or dm, um) is refused unless
    --units-ok. Writes scores.json, errors.csv, curves.png, per_object.png and recall.png;
    with several files every valid one is scored, then a side-by-side table,
    comparison.json and overlaid curves, and the invalid files are listed.

    Exit status: 0 every file scored, 1 a result file is invalid (the others are still
    scored and compared), 2 other errors.

    \b
    Examples:
      u6d-eval results.csv --split novel
      u6d-eval a.csv b.csv --bundle novel.u6d --auc absolute --max-threshold 0.1
      u6d-eval results.csv.gz --split novel --bop19 --metrics ADD-S,IADD,MSSD,MSPD
      u6d-eval a.csv b.csv --split novel --ci --label ours --label baseline
      u6d-eval masks_lmo-test.json --bundle lmo-test.u6d --coco segm
    """
    from u6d_bench.cli.validate import load_split
    from u6d_bench.errors import U6DError
    from u6d_bench.evaluation import (
        InvalidResultFile,
        evaluate_file,
        write_comparison,
        write_report,
    )
    from u6d_bench.evaluation.compare import short_labels
    from u6d_bench.evaluation.evaluate import metric_key
    from u6d_bench.evaluation.report import format_comparison, format_table
    from u6d_bench.evaluation.tables import format_per_object
    from u6d_bench.results.units import KIND as UNITS_KIND

    if not split and not bundle:
        raise U6DError("no split given", hint="pass --split NAME (see `u6d-bench info`) or "
                       "--bundle FILE.u6d.")
    names = [m for m in (s.strip() for s in metrics.split(",")) if m]
    for m in names:
        metric_key(m)  # unknown names fail before any work
    b = load_split(split, bundle)
    paths = [Path(p) for p in results]
    if coco_task:
        from u6d_bench.cli._eval_coco import run_coco

        return run_coco(paths, b, coco_task, bbox_type=bbox_type, out_dir=out_dir,
                        skip_invalid=skip_invalid_rows, ci=ci, n_resamples=ci_resamples,
                        seed=seed, quiet=quiet, as_json=as_json)
    if label_opts and len(label_opts) != len(paths):
        raise U6DError(f"{len(label_opts)} --label for {len(paths)} result files",
                       hint="give one --label per file, in the files' order, or none.")
    labels = list(label_opts) if label_opts else short_labels(paths)
    if len(set(labels)) < len(labels):
        raise U6DError("two files have the same --label", hint="make the labels unique.")
    talk = not quiet and not as_json
    options = dict(metrics=names, auc=auc_kind, max_threshold_m=max_threshold,
                   threshold=threshold_kind, factor=factor, bop19=bop19,
                   bop24=bop24, continuous_steps=continuous_steps,
                   vsd=False if no_vsd else (True if bop19 else None), data_root=data_root)
    if bop19 and not no_vsd and data_root is None:
        from u6d_bench.datasets.depth_store import open_depth

        open_depth(b)  # no depth: fail before any scoring, naming the fixes
    resampling = None
    if ci_unit is not None and not ci:
        raise U6DError("--ci-unit without --ci", hint="add --ci, or drop --ci-unit.")
    if ci:
        from u6d_bench.evaluation.bootstrap import resampling_for

        resampling = resampling_for(b, ci_resamples, seed, ci_unit)
    evaluations, outs, replicas, invalid = {}, {}, {}, {}
    for path, label in zip(paths, labels):
        try:
            with ExitStack() as stack:
                bars: list = []

                def accepted(report, path=path, label=label, stack=stack, bars=bars):
                    kept = report.table if report.bop_table is None else report.bop_table
                    dropped = report.n_rows - len(kept)
                    if dropped:
                        click.echo(f"warning: {path}: dropped {dropped} invalid rows of "
                                   f"{report.n_rows} (--skip-invalid-rows)", err=True)
                    if report.warnings and talk and (bop19 or bop24):
                        # the BOP modes' findings: one line per kind, with its count
                        for w in report.warnings:
                            click.echo(w.format(path), err=True)
                    elif report.warnings and talk:
                        _echo_warnings(report, path)
                    big = talk and len(report.table) >= LARGE_JOB_ROWS
                    if big:  # imported here: `--version` and small files need no numpy yet
                        from u6d_bench.geometry.jit import missing_numba_hint
                    hint = missing_numba_hint() if big else None
                    if hint:
                        click.echo(f"note: {hint}", err=True)
                    if talk:  # the bar opens once the file is accepted, closes after scoring
                        bars.append(stack.enter_context(click.progressbar(
                            length=1, label=f"scoring {label}", file=sys.stderr,
                            show_pos=True)))

                def progress(done, total, bars=bars):
                    if bars:
                        bars[0].length = total
                        bars[0].update(done - bars[0].pos)

                ev = evaluate_file(path, b, skip_invalid_rows=skip_invalid_rows,
                                   units_ok=units_ok, on_accepted=accepted,
                                   progress=progress if talk else None, **options)
        except InvalidResultFile as refused:
            report = refused.report
            if refused.reason == "units":
                units = [w for w in report.warnings if w.kind == UNITS_KIND]
                click.echo(units[0].format(path), err=True)
                click.echo(f"error: {path}: not scored, its translations look like another "
                           "unit (every estimate would fail). Fix t, or pass --units-ok to "
                           "score it as it is.", err=True)
                invalid[path] = "units"
                continue
            click.echo(report.format(max_per_kind=5), err=True)
            hint = "" if report.fatal or report.table is None else (
                " (or pass --skip-invalid-rows to drop them)")
            click.echo(f"error: {path} is not a valid result file; not scored. Fix the "
                       f"problems above{hint}; `u6d-validate {path}` lists every one.",
                       err=True)
            invalid[path] = "invalid"
            continue
        if resampling is not None:
            from u6d_bench.evaluation.bootstrap import attach_intervals, resolve_block_lengths

            # block:auto: lengths from the first file scored, kept for the others (paired
            # tests need the same resamples)
            resampling = resolve_block_lengths(resampling, ev)
            replicas[label] = attach_intervals(ev, resampling)
        if out_dir is None:
            out = path.parent / f"{_stem(path)}_eval"
        else:
            out = Path(out_dir) / label if len(paths) > 1 else Path(out_dir)
        removed: list[Path] = []
        outs[label] = write_report(ev, out, plots=not no_plots, removed=removed,
                                   figure_format=figure_format, dpi=dpi, table=table_format,
                                   label=label)
        evaluations[label] = ev
        if talk:
            click.echo(f"\n{label}" + ("" if label == _stem(path) else f"\n({path})"))
            click.echo(format_table(ev.scores))
            click.echo("\n" + format_per_object(ev.scores))
            for note in targets_notes(ev.scores):  # wrapped: the terminal is 100 wide
                click.echo(textwrap.fill(f"note: {note}", 100, subsequent_indent="  "),
                           err=True)
            click.echo("wrote " + ", ".join(str(p) for p in outs[label].values()))
            if removed:
                click.echo("removed from an earlier run (not written this time): "
                           + ", ".join(str(p) for p in removed))
    if len(evaluations) > 1:
        comp_dir = Path(out_dir) if out_dir else paths[0].parent / "comparison"
        paired = None
        if resampling is not None:
            from u6d_bench.evaluation.bootstrap import adjust_paired, paired_test

            first, *rest = list(evaluations)
            paired = adjust_paired({f"{lab} - {first}": paired_test(
                replicas[lab], replicas[first], resampling) for lab in rest})
        removed = []
        comp = write_comparison(evaluations, comp_dir, plots=not no_plots, paired=paired,
                                removed=removed, figure_format=figure_format, dpi=dpi,
                                table=table_format)
        if talk:
            click.echo("\n" + format_comparison({k: v.scores for k, v in evaluations.items()}))
            if paired:
                from u6d_bench.evaluation.compare import format_paired

                click.echo("\n" + format_paired(paired))
            click.echo("wrote " + ", ".join(str(p) for p in comp.values()))
            if removed:
                click.echo("removed from an earlier run (not written this time): "
                           + ", ".join(str(p) for p in removed))
    if as_json and evaluations:
        from u6d_bench.evaluation.report import scores_json

        doc = (next(iter(evaluations.values())).scores if len(paths) == 1
               else {k: v.scores for k, v in evaluations.items()})
        click.echo(scores_json(doc), nl=False)
    if invalid:
        click.echo(f"error: {len(invalid)} of {len(paths)} result files not scored: "
                   + ", ".join(f"{p} ({why})" for p, why in invalid.items()), err=True)
        sys.exit(1)


#: Warnings of an accepted file printed before scoring (all of them: u6d-validate).
SHOWN_WARNINGS = 5


def _echo_warnings(report, path) -> None:
    """The first few warnings of an accepted file, each with its line and fix, grouped
    by kind so that one many-row finding does not hide the others."""
    first: dict[str, list] = {}
    for w in report.warnings:
        first.setdefault(w.kind, []).append(w)
    shown = [ws[0] for ws in first.values()][:SHOWN_WARNINGS]
    n = len(report.warnings)
    click.echo(f"{path}: {n} warning{'s' if n != 1 else ''} (scored as written):", err=True)
    for w in shown:
        more = len(first[w.kind]) - 1
        click.echo("  " + w.format(path) + (f" (+{more} more like it)" if more else ""),
                   err=True)
    rest = n - sum(len(first[w.kind]) for w in shown)
    if rest or any(len(first[w.kind]) > 1 for w in shown):
        click.echo(f"  `u6d-validate {path}` lists every one"
                   + (f" ({rest} of other kinds not shown)" if rest else ""), err=True)


def targets_notes(scores: dict) -> list[str]:
    """Notes for BOP protocols scored without the dataset's targets file: BOP scores the
    instances of ``test_targets_bop19.json`` (``_bop24``), and without it every GT
    instance (image) of the split is scored, so the figures are not BOP's."""
    out = []
    for proto, name in (("bop19", "test_targets_bop19.json"),
                        ("bop24", "test_targets_bop24.json")):
        entry = scores.get(proto)
        src = entry.get("targets") if isinstance(entry, dict) else None
        if isinstance(src, str) and src.startswith("every"):
            n = entry.get("valid_gt", entry.get("targets_count"))
            count = f" ({n} GT instances)" if isinstance(n, int) else ""
            what = src.split(" (")[0]
            out.append(f"{proto.upper()}: {name} is missing from the tree the split was "
                       f"built from, so {what}{count} was scored instead of BOP's targets "
                       f"and the figures are not BOP's. Put {name} (from the dataset's "
                       "BOP base archive) in the dataset folder and rebuild the split.")
    out.extend(rules_notes(scores))
    return out


def rules_notes(scores: dict) -> list[str]:
    """Which dataset's rules (VSD delta, BOP24's estimates per image) the BOP protocols
    applied, said once: the toolkit takes them from the result file's name
    (``METHOD_DATASET-SPLIT``), so do the BOP modes where the file is named so."""
    for proto in ("bop19", "bop24"):
        entry = scores.get(proto)
        rules = entry.get("dataset_rules") if isinstance(entry, dict) else None
        if not isinstance(rules, dict) or not rules.get("dataset"):
            continue
        name, own = rules["dataset"], rules.get("bundle_dataset") or "?"
        if rules.get("from") == "result file name":
            other = "" if name == own else f"; the bundle's is {own!r}"
            return [f"BOP dataset rules: {name!r}, from the file name as in the toolkit{other}"]
        return [f"BOP dataset rules: {name!r}, the bundle's (the toolkit reads them from a "
                "file name)"]
    return []
