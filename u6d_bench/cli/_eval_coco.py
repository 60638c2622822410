"""`u6d-eval --coco segm|bbox`: BOP's 2D detection / segmentation scores (thin wrapper)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".json.gz", ".gz", ".json"):
        if name.endswith(suffix):
            return name[: -len(suffix)] or name
    return path.stem


def run_coco(paths: list[Path], bundle, task: str, *, bbox_type: str, out_dir: str | None,
             skip_invalid: bool, ci: bool, n_resamples: int, seed: int, quiet: bool,
             as_json: bool) -> None:
    """Validate and score each COCO result file; exit 1 when one is invalid."""
    from u6d_bench.evaluation.coco import InvalidCocoFile, evaluate_coco_file, format_coco_table
    from u6d_bench.evaluation.report import scores_json

    talk = not quiet and not as_json
    invalid, done = [], {}
    for path in paths:
        try:
            report, scores = evaluate_coco_file(path, bundle, task, bbox_type=bbox_type,
                                                skip_invalid=skip_invalid, ci=ci,
                                                n_resamples=n_resamples, seed=seed)
        except InvalidCocoFile as refused:
            click.echo(refused.report.format(max_per_kind=5), err=True)
            more = "" if refused.report.fatal else " (or pass --skip-invalid-rows to drop them)"
            click.echo(f"error: {path} is not a valid COCO result file; not scored. Fix the "
                       f"records above{more}.", err=True)
            invalid.append(path)
            continue
        dropped = scores["records_dropped_invalid"]
        if dropped:
            click.echo(f"warning: {path}: dropped {dropped} invalid records of "
                       f"{scores['records']} (--skip-invalid-rows)", err=True)
        if report.warnings and talk:
            kinds = sorted({w.kind for w in report.warnings})
            click.echo(f"{path}: {len(report.warnings)} warnings ({', '.join(kinds)}); e.g. "
                       + report.format(max_per_kind=1).splitlines()[0], err=True)
        if scores["detections_not_evaluated"] and talk:
            click.echo(f"note: {scores['detections_not_evaluated']} records are for images "
                       "outside the targets (or lack the task's field) and are not scored, as "
                       "in the toolkit", err=True)
        out = Path(out_dir) if out_dir else path.parent / f"{_stem(path)}_eval"
        if out_dir and len(paths) > 1:
            out = out / _stem(path)
        out.mkdir(parents=True, exist_ok=True)
        suffix = "_modal" if task == "bbox" and bbox_type == "modal" else ""
        target = out / f"scores_coco_{task}{suffix}.json"
        target.write_text(scores_json(scores))
        done[str(path)] = scores
        if talk:
            click.echo(f"\n{_stem(path)}\n{format_coco_table(scores)}\nwrote {target}")
    if as_json and done:
        doc = next(iter(done.values())) if len(paths) == 1 else done
        click.echo(json.dumps(doc, indent=1, sort_keys=True))
    if invalid:
        click.echo(f"error: {len(invalid)} of {len(paths)} result files not scored: "
                   + ", ".join(map(str, invalid)), err=True)
        sys.exit(1)
