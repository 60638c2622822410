"""`u6d-validate`: check a result file, list every problem with its line and fix."""

from __future__ import annotations

import json
import sys

import click

from u6d_bench.cli._common import friendly_errors, version_option


def load_split(split: str | None, bundle: str | None):
    """The Bundle named by --bundle (a path) or --split (a registered name), or None."""
    from u6d_bench.datasets.bundle import find_bundle, load_bundle

    if bundle:
        return load_bundle(bundle)
    if split:
        return load_bundle(find_bundle(split))
    return None


#: What "OK" does not cover when no split is given (the checks that need the split).
SKIPPED_WITHOUT_SPLIT = (
    "no --split/--bundle, so the checks that need the split were skipped: image and "
    "object ids against the split, objects not in their image, t's units against the "
    "GT distances, centres outside the images, transposed rotations and inverted poses "
    "against the GT (the format, rotations, duplicates, times and t_z <= 0 were "
    "checked). Pass --split NAME or --bundle FILE for all of them.")


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option("u6d-validate")
@click.argument("results", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--split", help="Check ids against this registered split (e.g. novel).")
@click.option("--bundle", type=click.Path(dir_okay=False),
              help="Check ids against this bundle file (overrides --split).")
@click.option("--bop", "bop", is_flag=True,
              help="Read the file as the BOP toolkit's scripts do (the rules of u6d-eval "
                   "--bop19/--bop24), and warn about every reason the official scripts "
                   "and the BOP server would reject it.")
@click.option("--bop19", "bop19", is_flag=True, help="Same as --bop.")
@click.option("--bop24", "bop24", is_flag=True, help="Same as --bop.")
@click.option("--all", "show_all", is_flag=True, help="List every finding (default: 20 per kind).")
@click.option("--json", "as_json", is_flag=True, help="Print the findings as JSON.")
@click.option("-q", "--quiet", is_flag=True, help="Print only the summary line.")
@friendly_errors
def main(results, split, bundle, bop, bop19, bop24, show_all, as_json, quiet):
    """Check result files (BOP19 CSV: scene_id,im_id,obj_id,score,R,t,time; .csv or .csv.gz).

    Reports every problem with its line number, the offending value and the fix, then a
    summary. Without --split/--bundle the ids are not checked against a split.
    With --bop (or --bop19/--bop24) the rules are the BOP modes' of u6d-eval: what the
    toolkit scores is a warning per kind with its count, and every reason the toolkit's
    own scripts would reject the file is a warning.

    Exit status: 0 valid (warnings allowed), 1 any error, 2 the file could not be read.
    """
    from u6d_bench.datasets.store import splits_holding
    from u6d_bench.results import validate_file

    b = load_split(split, bundle)
    reports = [validate_file(p, bundle=b, bop=bop or bop19 or bop24,
                             suggest_splits=lambda keys: splits_holding(keys, exclude=b))
               for p in results]
    if as_json:
        click.echo(json.dumps([r.to_dict() for r in reports], indent=1))
    else:
        for r in reports:
            click.echo(r.summary() if quiet else r.format(None if show_all else 20))
        if b is None:
            click.echo(f"note: {SKIPPED_WITHOUT_SPLIT}", err=True)
    sys.exit(0 if all(r.ok for r in reports) else 1)
