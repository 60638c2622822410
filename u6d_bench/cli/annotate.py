"""``u6d-annotate-symmetry``: find a mesh's symmetries and write them as a spec."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from u6d_bench.cli._common import friendly_errors, version_option
from u6d_bench.errors import U6DError

_EXT = {"yaml": ".yaml", "bop": ".json", "authors": ".json"}


@click.command(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@version_option("u6d-annotate-symmetry")
@click.argument("path", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    help="Write the spec here (a file; a folder in batch mode; '-' = stdout).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["yaml", "bop", "authors"]),
    default="yaml",
    show_default=True,
    help="yaml: our format (metres); bop: a models_info.json entry (mm); authors: the "
    "x/y/z order dict (only when the axes are the model axes through the origin).",
)
@click.option(
    "--texture",
    type=click.Choice(["auto", "on", "off"]),
    default="auto",
    show_default=True,
    help="Appearance mode: a symmetry counts only if it maps colours onto matching colours "
    "(vertex, face or texture colours). auto = where the mesh has colour.",
)
@click.option(
    "--tol-rel",
    default="auto",
    show_default=True,
    help="Residual tolerance as a fraction of the diameter (p98 of point-to-surface "
    "distances), or auto: 0.025 for a mesh that looks scanned (dense, no exactly coplanar "
    "faces), 0.01 for a CAD model; the summary says which and why.",
)
@click.option(
    "--max-order",
    type=int,
    default=12,
    show_default=True,
    help="Highest finite order tried; higher looks continuous.",
)
@click.option(
    "--seed", type=int, default=0, show_default=True, help="Seed of the surface sampling."
)
@click.option(
    "--time-budget",
    type=float,
    default=60.0,
    show_default=True,
    help="Seconds per mesh; when exceeded the best result so far is returned, marked "
    "unknown/partial.",
)
@click.option("--plot", type=click.Path(path_type=Path), help="Save a picture of the axes (PNG).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON instead.")
@click.option(
    "--units",
    type=click.Choice(["auto", "m", "mm", "cm"]),
    default="auto",
    show_default=True,
    help="Units of the mesh file; auto: mm when the bounding-box diagonal exceeds 5 units.",
)
@click.option(
    "--names",
    type=click.Path(path_type=Path),
    help="Batch mode: YAML/JSON map of object id -> name used in the spec file names.",
)
@friendly_errors
def main(
    path, output, fmt, texture, tol_rel, max_order, seed, time_budget, plot, as_json, units, names
):
    """Annotate the symmetries of the mesh PATH (OBJ, PLY, STL, GLB, ...).

    Prints the group (C1, C2, D4, D-inf, O, I, SO(3), ...), its axes with orders and
    residuals, the units assumed and the time taken, and writes the spec with -o.

    PATH may be a folder: a BOP models/ folder (obj_NNNNNN.ply; its models_info.json is
    read, and a warning names every object whose label the annotation contradicts), a BOP
    dataset root (its models/), or any folder of meshes, searched recursively: one object
    per mesh file, except that a folder holding textured.obj or nontextured.ply (YCB-Video,
    GraspNet) is one object. What is skipped, and why, is listed on stderr. -o DIR then
    receives one spec per object (<obj_id>_<name>.yaml) and a models_info.json with the
    symmetry fields filled in.

    The headline is the group written (the appearance group where colour was checked);
    the next line gives the shape-only group when it differs. With -o - stdout holds the
    spec alone and the summary (or --json) goes to stderr.
    """
    from u6d_bench.symmetry.annotate import Options

    if tol_rel != "auto":
        try:
            tol_rel = float(tol_rel)
        except ValueError:
            raise U6DError(f"--tol-rel must be auto or a number, got {tol_rel!r}",
                           hint="e.g. --tol-rel 0.025 (2.5 % of the diameter).") from None
    options = Options(
        tol_rel=tol_rel, max_order=max_order, texture=texture, seed=seed, time_budget=time_budget
    )
    unit = None if units == "auto" else units
    if path.is_dir():
        _batch(path, output, fmt, options, unit, names, as_json, plot)
        return
    if names is not None:
        raise U6DError("--names is for batch mode (PATH a folder)")
    _single(path, output, fmt, options, unit, as_json, plot)


def _single(path, output, fmt, options, unit, as_json, plot):
    from u6d_bench.symmetry.annotate import annotate_file
    from u6d_bench.symmetry.annotate import report as rp
    from u6d_bench.symmetry.annotate.batch import object_name

    a = annotate_file(path, options, unit)
    text = _spec_text(a, options, fmt, obj_id=None, name=object_name(path))
    to_stdout = output is not None and str(output) == "-"
    if output is not None and not to_stdout:
        rp.write(output, text)
    if plot is not None:
        from u6d_bench.symmetry.annotate.plotting import plot_axes

        plot_axes(a, a.samples, plot)
    # With -o - stdout carries the spec alone; the summary (or --json) goes to stderr.
    if as_json:
        click.echo(json.dumps(rp.to_dict(a, options), indent=2), err=to_stdout)
    else:
        click.echo(rp.summary(a, options), err=to_stdout)
        if output is not None and not to_stdout:
            click.echo(f"  wrote {output} ({fmt})")
    if to_stdout:
        sys.stdout.write(text)
        sys.stdout.flush()
    if not a.complete:
        click.echo(
            f"warning: {path}: time budget of {options.time_budget:g} s ran out; the result is "
            "partial (raise --time-budget)",
            err=True,
        )


def _spec_text(a, options, fmt, obj_id, name):
    from u6d_bench.symmetry.annotate import report as rp

    meta = {"name": name, **rp.provenance(a, options)}
    if obj_id is not None:
        meta = {"obj_id": obj_id, **meta}
    entry = rp.bop_entry(a) if fmt == "bop" else None
    return rp.render(a.spec, fmt, meta=meta, entry=entry, diameter_m=a.diameter_m)


def _batch(folder, output, fmt, options, unit, names, as_json, plot):
    from u6d_bench.symmetry.annotate import annotate_file
    from u6d_bench.symmetry.annotate import report as rp
    from u6d_bench.symmetry.annotate.batch import (
        discover,
        label_disagreement,
        read_models_info,
        read_names,
    )

    if output is None or str(output) == "-":
        raise U6DError(
            "batch mode needs -o DIR (one spec per object and a models_info.json go there)"
        )
    if output.exists() and not output.is_dir():
        raise U6DError("batch output must be a folder", path=output)
    found = discover(folder, read_names(names) if names else None)
    items = found.items
    info_in = read_models_info(found.models_dir) if found.models_dir is not None else {}
    _say_discovery(folder, found)
    info_out: dict = {}
    rows = []
    start = time.perf_counter()
    for it in items:
        try:
            a = annotate_file(it.path, options, unit)
        except U6DError as e:
            click.echo(f"error: {e}", err=True)
            rows.append({"obj_id": it.obj_id, "name": it.name, "error": e.message})
            continue
        out = output / (it.stem + _EXT[fmt])
        try:
            rp.write(out, _spec_text(a, options, fmt, it.obj_id, it.name))
        except U6DError as e:
            if fmt != "authors":
                raise
            click.echo(f"warning: object {it.obj_id} ({it.name}): {e.message}", err=True)
        given = info_in.get(str(it.obj_id))
        differs = label_disagreement(given, a.spec) if isinstance(given, dict) else None
        if differs:
            click.echo(
                f"warning: object {it.obj_id} ({it.name}): {differs}; "
                f"{output / 'models_info.json'} has the annotation's fields (check which is right)",
                err=True,
            )
        info_out[str(it.obj_id)] = rp.bop_entry(a, given)
        if plot is not None:
            from u6d_bench.symmetry.annotate.plotting import plot_axes

            plot_axes(a, a.samples, Path(plot) / f"{it.stem}.png")
        d = rp.to_dict(a, options)
        d.update(obj_id=it.obj_id, name=it.name, spec_file=str(out), source=str(it.path))
        if differs:
            d["input_label_differs"] = differs
        rows.append(d)
        if not as_json:
            shape = a.geometric.spec.group_name
            other = "" if a.appearance is None else f" (shape alone {shape})"
            flag = "" if a.complete else "  (partial)"
            kind = ("" if not a.tol_note.startswith("auto")
                    else " [auto: scan]" if "scanned" in a.tol_note else " [auto: CAD]")
            click.echo(
                f"{it.obj_id:>4} {it.name:<28} writes {a.spec.group_name:<6}{other:<20} "
                f"{a.time_s:6.2f} s  {a.units}  {rp.margin_text(a)}{kind}{flag}"
            )
    rp.write(output / "models_info.json", json.dumps(info_out, indent=2) + "\n")
    if as_json:
        click.echo(json.dumps(rows, indent=2))
    else:
        click.echo(
            f"{len(items)} objects in {time.perf_counter() - start:.1f} s; wrote {output}/"
            f"<id>_<name>{_EXT[fmt]} and {output / 'models_info.json'}"
        )
    if any("error" in r for r in rows):
        sys.exit(2)


def _say_discovery(folder, found) -> None:
    """Tell (on stderr) what batch mode took as objects and what it skipped, and why."""
    where = "BOP models folder " + str(found.models_dir) if found.layout == "bop" else "meshes"
    click.echo(
        f"{folder}: {len(found.items)} objects ({where}; one object per mesh file"
        + (
            ", a folder with textured.obj/nontextured.ply is one object"
            if found.layout != "bop"
            else ""
        )
        + ")",
        err=True,
    )
    for p, why in found.skipped:
        click.echo(f"  skipped {p}: {why}", err=True)
    if found.other_files:
        click.echo(
            f"  ignored {found.other_files} non-mesh files (textures, materials, ...)", err=True
        )


if __name__ == "__main__":
    main()
