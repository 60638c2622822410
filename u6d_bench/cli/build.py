"""`u6d-bench build | info | verify | register`: make, inspect, check and register bundles."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import click

from u6d_bench.cli._common import friendly_errors
from u6d_bench.datasets.registry import kind_names

#: the dataset kinds, from the one table (u6d_bench.datasets.registry); no loader imported
KINDS = kind_names()


def _canonical_command(kind, root, opts: dict) -> str:
    """The command line as parsed (deterministic: no argv quirks, defaults left out)."""
    parts = ["u6d-bench", "build", kind, str(root)]
    for flag, value in opts.items():
        if value is None or value is False:
            continue
        parts += [flag] if value is True else [flag, str(value)]
    return " ".join(shlex.quote(p) for p in parts)


@click.command(name="build")
@click.argument("kind", type=click.Choice(KINDS))
@click.argument("root", type=click.Path(path_type=Path))
@click.option(
    "--split",
    help="Split (graspnet: novel|similar|seen|train|test; ycbv: keyframe|"
    "val|train|trainval; bop: the split folder, default test).",
)
@click.option(
    "--camera",
    help="graspnet: realsense (default) or kinect; bop: a camera suffix such as primesense.",
)
@click.option(
    "-o",
    "--output",
    "output",
    required=True,
    type=click.Path(path_type=Path),
    help="The bundle file to write (.u6d).",
)
@click.option(
    "--name",
    help="Split name to register under (default: novel, novel-kinect, "
    "lmo-test, ycbv-keyframe, synthetic...).",
)
@click.option(
    "--points",
    "n_points",
    default=2000,
    show_default=True,
    help="Area-uniform surface samples per object.",
)
@click.option("--seed", default=0, show_default=True, help="Seed of the surface sampling.")
@click.option("--vertices", is_flag=True, help="Use the mesh vertices as evaluation points.")
@click.option(
    "--specs",
    type=click.Path(path_type=Path),
    help="Symmetry specs: a folder of <obj_id>_<name>.yaml or a models_info.json "
    "(overrides symmetry_specs/<dataset>/ and the dataset's own).",
)
@click.option(
    "--assume-asymmetric",
    is_flag=True,
    help="Objects without any spec get no symmetry instead of an error.",
)
@click.option("--scenes", help="Only these scenes, e.g. 160-165,170.")
@click.option("--objects", "objects_", help="Only these object ids, e.g. 1,5-9.")
@click.option("--models", default=None, help="bop: model folder (models or models_eval).")
@click.option(
    "--dataset",
    "dataset_name",
    default=None,
    help="bop, synthetic: the dataset's name (object names, symmetry_specs/NAME, the "
    "split name NAME-SPLIT, the BOP toolkit's dataset rules). Default: the tree's folder "
    "name, said on the first output line.",
)
@click.option(
    "--no-xml-check",
    is_flag=True,
    help="graspnet: skip cross-checking annotations/*.xml against meta/*.mat.",
)
@click.option(
    "--with-depth/--no-depth",
    "with_depth",
    default=None,
    help="Store what BOP19's VSD needs (depth of the images with GT, meshes). "
    "Default: on for BOP trees that have depth images.",
)
@click.option(
    "--with-masks/--no-masks",
    "with_masks",
    default=None,
    help="Store the 2D ground truth of u6d-eval --coco (visible masks as RLE, modal and "
    "amodal boxes). Default: on for BOP trees that have mask_visib/ (or "
    "scene_gt_coco.json); without it 2D scoring is unavailable.",
)
@click.option(
    "--register",
    "do_register",
    is_flag=True,
    help="Also register the bundle in the data directory ($U6D_DATA, ~/.u6d).",
)
@friendly_errors
def build(
    kind,
    root,
    split,
    camera,
    output,
    name,
    n_points,
    seed,
    vertices,
    specs,
    assume_asymmetric,
    scenes,
    objects_,
    models,
    dataset_name,
    no_xml_check,
    with_depth,
    with_masks,
    do_register,
):
    """Build a benchmark bundle from a dataset tree.

    \b
    Examples:
      u6d-bench build graspnet /data/graspnet --split novel -o novel.u6d
      u6d-bench build graspnet /data/graspnet --split novel --camera kinect -o novel-kinect.u6d
      u6d-bench build ycbv /data/YCB_Video_Dataset -o ycbv-keyframe.u6d
      u6d-bench build bop /data/bop/lmo --split test -o lmo-test.u6d
      u6d-bench build synthetic ./synth -o synthetic.u6d --register
    """
    from u6d_bench.datasets.base import parse_ranges
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.registry import get_kind, open_dataset
    from u6d_bench.datasets.store import register_bundle
    from u6d_bench.errors import U6DError

    takes = get_kind(kind).options  # a loader-specific flag is ignored by the others
    options = {}
    if scenes:
        options["scenes"] = parse_ranges(scenes)
    if objects_:
        options["obj_ids"] = parse_ranges(objects_)
    if models and "models" in takes:
        options["models"] = models
    if no_xml_check and "check_annotations" in takes:
        options["check_annotations"] = False
    if dataset_name and "name" in takes:
        options["name"] = dataset_name
    elif dataset_name:
        raise U6DError(f"--dataset is for BOP-layout trees, not {kind}",
                       hint="leave it out: the dataset of this kind is fixed.")
    ds = open_dataset(kind, root, split=split, camera=camera, **options)
    if "name" in takes:
        from u6d_bench.datasets.build import dataset_name_notes

        first, notes = dataset_name_notes(ds, given=bool(dataset_name))
        click.echo(first)
        for note in notes:
            click.echo(f"warning: {note}", err=True)
    command = _canonical_command(
        kind,
        root,
        {
            "--split": split,
            "--camera": camera,
            "-o": output,
            "--name": name,
            "--points": n_points if n_points != 2000 else None,
            "--seed": seed or None,
            "--vertices": vertices,
            "--specs": specs,
            "--assume-asymmetric": assume_asymmetric,
            "--scenes": scenes,
            "--objects": objects_,
            "--models": models,
            "--dataset": dataset_name,
            "--no-xml-check": no_xml_check,
            "--with-depth": with_depth is True,
            "--no-depth": with_depth is False,
            "--with-masks": with_masks is True,
            "--no-masks": with_masks is False,
        },
    )
    bundle = build_bundle(
        ds,
        output,
        n_points=n_points,
        seed=seed,
        use_vertices=vertices,
        specs=specs,
        assume_asymmetric=assume_asymmetric,
        command=command,
        name=name,
        with_depth=with_depth,
        with_masks=with_masks,
    )
    c = bundle.manifest["counts"]
    click.echo(
        f"wrote {output} ({output.stat().st_size / 1e6:.2f} MB): split {bundle.split!r}, "
        f"{c['images']} images, {c['gt_instances']} GT instances, {c['objects']} objects; "
        f"sha256 {bundle.sha256[:16]}"
    )
    coco_gt = str(bundle.manifest.get("coco_gt") or "")
    if coco_gt.startswith("not stored"):
        click.echo(f"note: 2D ground truth {coco_gt}; 2D scoring (u6d-eval --coco) is "
                   "unavailable with this bundle", err=True)
    n_dis = bundle.manifest.get("annotation_disagreements")
    if n_dis:
        click.echo(
            f"warning: {n_dis} XML/.mat annotation disagreements (the .mat poses were "
            "used); see the warnings above",
            err=True,
        )
    if do_register:
        click.echo(f"registered {register_bundle(output)}")


def _resolve(arg: Path) -> Path:
    """A bundle path, or the registered bundle of a split name (e.g. ``novel``)."""
    from u6d_bench.datasets.store import find_bundle

    if arg.exists() or arg.suffix == ".u6d" or len(arg.parts) > 1:
        return arg
    return find_bundle(str(arg))


def _fmt_m(x: float) -> str:
    return f"{x * 1000:.1f} mm"


def _id_kind(manifest) -> str:
    """What the id covers (bundles written before provenance.json: the whole file)."""
    if manifest.provenance or manifest.get("provenance_member"):
        return "content id: sha256 of manifest.json; provenance not covered"
    return "file sha256: an older bundle, without a content id"


@click.command(name="info")
@click.argument("bundle", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the manifest and counts as JSON.")
@click.option("--members", is_flag=True, help="Also list every member's sha256.")
@friendly_errors
def info(bundle, as_json, members):
    """Print a bundle's manifest, counts and objects (after verifying its checksums).

    BUNDLE is a .u6d file or the name of a registered split (e.g. novel).
    """
    from u6d_bench.datasets.bundle import load_bundle
    from u6d_bench.datasets.visibility import visibility_histogram

    bundle = _resolve(bundle)
    b = load_bundle(bundle)
    man = dict(b.manifest)
    listed = man.pop("members", {})
    summary = b.summary()
    vis = visibility_histogram(b.gt.visib_fract)
    if as_json:
        out = {"path": str(bundle), "sha256": b.sha256, "manifest": man, "counts": summary,
               "visibility": vis}
        if members:
            out["members"] = listed
        out["objects"] = [
            {
                "obj_id": o.obj_id,
                "name": o.name,
                "symmetry": o.spec.group_name,
                "diameter_m": o.diameter_m,
                "box_diagonal_m": o.box_diagonal_m,
                "n_points": len(o.points),
            }
            for o in b.objects.values()
        ]
        click.echo(json.dumps(out, indent=1, sort_keys=True, default=str))
        return
    click.echo(f"bundle   {bundle}")
    click.echo(f"sha256   {b.sha256}  ({_id_kind(b.manifest)})")
    for key in sorted(man):
        if key in ("counts", "spec_sources"):
            continue
        click.echo(f"{key:<28} {man[key]}")
    click.echo(
        f"counts   {summary['images']} images in {summary['scenes']} scenes, "
        f"{summary['gt_instances']} GT instances, {summary['objects']} objects"
    )
    if vis["unknown"] < len(b.gt):
        cells = "  ".join(f"{lab}: {c}" for lab, c in zip(vis["bins"], vis["counts"]))
        click.echo(f"visible  {cells}  ({100 * vis['share_below_0.5']:.0f} % under half visible"
                   + (f"; {vis['unknown']} unknown)" if vis["unknown"] else ")"))
    else:
        click.echo("visible  unknown (the tree had no scene_gt_info.json)")
    sources = man.get("spec_sources", {})
    click.echo(
        f"{'obj_id':>6}  {'name':<24} {'symmetry':<9} {'diameter':>10} {'box diag':>10} "
        f"{'points':>6} {'GT':>6}  spec source"
    )
    for oid, o in b.objects.items():
        click.echo(
            f"{oid:>6}  {o.name[:24]:<24} {o.spec.group_name:<9} {_fmt_m(o.diameter_m):>10} "
            f"{_fmt_m(o.box_diagonal_m):>10} {len(o.points):>6} "
            f"{summary['gt_per_object'].get(oid, 0):>6}  {sources.get(str(oid), '')}"
        )
    if members:
        for name in sorted(listed):
            click.echo(f"  {listed[name]}  {name}")


@click.command(name="verify")
@click.argument("bundles", nargs=-1, required=True, type=click.Path(path_type=Path))
@friendly_errors
def verify(bundles):
    """Check that each bundle's members match the sha256 sums in its manifest.

    Each BUNDLE is a .u6d file or the name of a registered split.
    """
    from u6d_bench.datasets.bundle import inspect_bundle

    for path in map(_resolve, bundles):
        man, bid = inspect_bundle(path)  # bid: the id info, scores.json and the leaderboard use
        click.echo(
            f"ok  {path}: split {man.split!r}, {len(man.members)} members verified, "
            f"sha256 {bid}"
        )


@click.command(name="register")
@click.argument("bundle", required=False, type=click.Path(path_type=Path))
@click.option("--name", help="Register under this split name (default: the manifest's split).")
@click.option(
    "--data-dir",
    type=click.Path(path_type=Path),
    help="Data directory (default $U6D_DATA, else ~/.u6d).",
)
@click.option("--list", "list_", is_flag=True, help="List the registered bundles.")
@friendly_errors
def register(bundle, name, data_dir, list_):
    """Register a bundle so that `u6d-eval results.csv --split NAME` finds it.

    The bundle is verified and copied to <data dir>/bundles/<split>.u6d.
    """
    from u6d_bench.datasets.store import _bundles_dir, list_bundles, register_bundle
    from u6d_bench.errors import U6DError

    if bundle is not None:
        dest = register_bundle(bundle, data_dir, name=name)
        click.echo(f"registered {bundle} as split {dest.stem!r}: {dest}")
    elif not list_:
        raise U6DError("give a bundle to register, or --list", hint="u6d-bench register X.u6d")
    if list_:
        known = list_bundles(data_dir)
        if not known:
            click.echo(f"no bundles registered in {_bundles_dir(data_dir)}")
        for split, path in known.items():
            click.echo(f"{split:<24} {path}")
