"""`u6d-eval`: score result files against a split (validate, match, metrics, AUC, report)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from u6d_bench.cli._common import friendly_errors
from u6d_bench.geometry.jit import missing_numba_hint

#: From this many rows on, `u6d-eval` suggests the compiled kernels when numba is missing.
LARGE_JOB_ROWS = 10_000


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".csv.gz", ".gz", ".csv"):
        if name.endswith(suffix):
            return name[: -len(suffix)] or name
    return path.stem


def _labels(paths: list[Path]) -> list[str]:
    labels = [_stem(p) for p in paths]
    if len(set(labels)) < len(labels):  # same names in different folders
        labels = [f"{lab}-{i + 1}" for i, lab in enumerate(labels)]
    return labels


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("results", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--split", help="Registered split to score against (e.g. novel).")
@click.option("--bundle", type=click.Path(dir_okay=False),
              help="Bundle file to score against (overrides --split).")
@click.option("--metrics", default="ADD,ADD-S,IADD,ACPD", show_default=True,
              help="Comma-separated: ADD, ADD-S, IADD, ACPD, MCPD, MSSD, MSPD, RE, TE (or any "
                   "registry name, e.g. mssd_exact). ACPD/MCPD skip objects without a finite "
                   "symmetry group.")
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
@click.option("--no-plots", is_flag=True, help="Skip curves.png and per_object.png.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
@click.option("--json", "as_json", is_flag=True, help="Print scores.json to stdout.")
@friendly_errors
def main(results, split, bundle, metrics, auc_kind, max_threshold, threshold_kind, factor,
         bop19, data_root, no_vsd, bop24, continuous_steps, out_dir, skip_invalid_rows,
         no_plots, quiet, as_json):
    """Score BOP19 result files (scene_id,im_id,obj_id,score,R,t,time; t in mm).

    Each file is validated first; a file with errors is refused (listing them) unless
    --skip-invalid-rows. Writes scores.json, errors.csv, curves.png and per_object.png;
    with several files also a side-by-side table, comparison.json and overlaid curves.

    Exit status: 0 scored, 1 a result file is invalid, 2 other errors.

    \b
    Examples:
      u6d-eval results.csv --split novel
      u6d-eval a.csv b.csv --bundle novel.u6d --auc absolute --max-threshold 0.1
      u6d-eval results.csv.gz --split novel --bop19 --metrics ADD-S,IADD,MSSD,MSPD
    """
    from u6d_bench.cli.validate import load_split
    from u6d_bench.errors import U6DError
    from u6d_bench.evaluation import evaluate, write_comparison, write_report
    from u6d_bench.evaluation.evaluate import metric_key, sha256_of
    from u6d_bench.evaluation.report import format_comparison, format_table
    from u6d_bench.results import validate_file

    if not split and not bundle:
        raise U6DError("no split given", hint="pass --split NAME (see `u6d-bench info`) or "
                       "--bundle FILE.u6d.")
    names = [m for m in (s.strip() for s in metrics.split(",")) if m]
    for m in names:
        metric_key(m)  # unknown names fail before any work
    b = load_split(split, bundle)
    paths = [Path(p) for p in results]
    labels = _labels(paths)
    talk = not quiet and not as_json
    options = dict(metrics=names, auc=auc_kind, max_threshold_m=max_threshold,
                   threshold=threshold_kind, factor=factor, bop19=bop19,
                   bop24=bop24, continuous_steps=continuous_steps,
                   vsd=False if no_vsd else (True if bop19 else None), data_root=data_root)
    if bop19 and not no_vsd and data_root is None:
        from u6d_bench.datasets.depth_store import open_depth

        open_depth(b)  # no depth: fail before any scoring, naming the fixes
    evaluations, outs = {}, {}
    for path, label in zip(paths, labels):
        report = validate_file(path, bundle=b)
        if not report.ok and (report.fatal or report.table is None or not skip_invalid_rows):
            click.echo(report.format(max_per_kind=5), err=True)
            hint = "" if report.fatal or report.table is None else (
                " (or pass --skip-invalid-rows to drop them)")
            click.echo(f"error: {path} is not a valid result file; not scored. Fix the "
                       f"problems above{hint}; `u6d-validate {path}` lists every one.",
                       err=True)
            sys.exit(1)
        table = report.table
        dropped = report.n_rows - len(table)
        if dropped:
            click.echo(f"warning: {path}: dropped {dropped} invalid rows of {report.n_rows} "
                       "(--skip-invalid-rows)", err=True)
        if report.warnings and talk:
            click.echo(f"{path}: {len(report.warnings)} warnings (u6d-validate lists them)",
                       err=True)
        info = {"path": str(path), "sha256": sha256_of(path), "rows": report.n_rows,
                "valid_rows": len(table), "dropped_invalid_rows": dropped,
                "skip_invalid_rows": bool(skip_invalid_rows), "warnings": len(report.warnings)}
        hint = missing_numba_hint() if talk and len(table) >= LARGE_JOB_ROWS else None
        if hint:
            click.echo(f"note: {hint}", err=True)
        if talk:
            with click.progressbar(length=1, label=f"scoring {label}", file=sys.stderr,
                                   show_pos=True) as bar:
                def progress(done, total, bar=bar):
                    bar.length = total
                    bar.update(done - bar.pos)

                ev = evaluate(b, table, results_info=info, progress=progress, **options)
        else:
            ev = evaluate(b, table, results_info=info, **options)
        if out_dir is None:
            out = path.parent / f"{_stem(path)}_eval"
        else:
            out = Path(out_dir) / label if len(paths) > 1 else Path(out_dir)
        outs[label] = write_report(ev, out, plots=not no_plots)
        evaluations[label] = ev
        if talk:
            click.echo(f"\n{label}")
            click.echo(format_table(ev.scores))
            click.echo("wrote " + ", ".join(str(p) for p in outs[label].values()))
    if len(paths) > 1:
        comp_dir = Path(out_dir) if out_dir else paths[0].parent / "comparison"
        comp = write_comparison(evaluations, comp_dir, plots=not no_plots)
        if talk:
            click.echo("\n" + format_comparison({k: v.scores for k, v in evaluations.items()}))
            click.echo("wrote " + ", ".join(str(p) for p in comp.values()))
    if as_json:
        from u6d_bench.evaluation.report import scores_json

        doc = (next(iter(evaluations.values())).scores if len(paths) == 1
               else {k: v.scores for k, v in evaluations.items()})
        click.echo(scores_json(doc), nl=False)
