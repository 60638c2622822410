"""`u6d-vis`: pose overlays and a worst-cases gallery (PNGs + a static index.html)."""

from __future__ import annotations

import sys

import click

from u6d_bench.cli._common import friendly_errors


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("results", type=click.Path(dir_okay=False))
@click.option("--split", help="Registered split the results are for (e.g. novel).")
@click.option("--bundle", type=click.Path(dir_okay=False),
              help="Bundle file (overrides --split).")
@click.option("--data", "data_root", type=click.Path(file_okay=False),
              help="Dataset folder with the images and meshes (default: the folder the "
                   "bundle was built from). A bundle carries no images.")
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Output folder for the PNGs and index.html.")
@click.option("--images", multiple=True, metavar="SCENE/IM",
              help="Draw these whole images (repeatable, or several after one --images).")
@click.option("--worst", type=click.IntRange(min=1), default=None,
              help="The N matched instances with the largest --metric error, one crop each "
                   "(the default: 10).")
@click.option("--random", "n_random", type=click.IntRange(min=1), default=None,
              help="N random images.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of --random.")
@click.option("--metric", default="IADD", show_default=True,
              help="Error in the labels and for --worst (ADD, ADD-S, IADD, ACPD, MSSD...).")
@click.option("--symmetric", is_flag=True,
              help="Also outline the nearest symmetric copy of the GT that IADD chose.")
@click.option("--hide-gt", is_flag=True,
              help="Draw estimates only (implied for bundles marked gt_hidden).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar.")
@click.argument("more_images", nargs=-1, metavar="[SCENE/IM]...")
@friendly_errors
def main(results, split, bundle, data_root, out_dir, images, worst, n_random, seed, metric,
         symmetric, hide_gt, quiet, more_images):
    """Draw each estimate's silhouette (outline + translucent depth-shaded fill) over the
    image, the GT outline in another colour, and a label with the object, score and error.

    \b
    Examples:
      u6d-vis results.csv --split novel --data /data/graspnet -o vis/ --worst 20
      u6d-vis results.csv --bundle b.u6d -o vis/ --images 48/0 48/12 --symmetric
      u6d-vis results.csv --split novel -o vis/ --random 8 --seed 1
    """
    from u6d_bench.cli.validate import load_split
    from u6d_bench.errors import U6DError
    from u6d_bench.evaluation.vis import make_gallery
    from u6d_bench.results import read_results

    if not split and not bundle:
        raise U6DError("no split given", hint="pass --split NAME or --bundle FILE.u6d.")
    b = load_split(split, bundle)
    table = read_results(results, bundle=b)
    ids = list(images) + list(more_images)
    bar = None
    if not quiet:
        bar = click.progressbar(length=1, label="drawing", file=sys.stderr, show_pos=True)

    def progress(done, total):
        if bar is not None:
            bar.length = total
            bar.update(done - bar.pos)

    try:
        gallery = make_gallery(b, table, out_dir, data_root=data_root, images=ids or None,
                               worst=worst, random=n_random, seed=seed, metric=metric,
                               symmetric=symmetric, hide_gt=hide_gt, progress=progress)
    finally:
        if bar is not None:
            bar.render_finish()
    if gallery.skipped:
        s, i, missing = gallery.skipped[0]
        click.echo(f"--worst: skipped {len(gallery.skipped)} worse instance(s) whose image "
                   f"is not on disk (first: scene {s} image {i}"
                   + (f", {missing}" if missing is not None else "") + ")", err=True)
    click.echo(f"wrote {len(gallery.panels)} pictures and {gallery.index}")


if __name__ == "__main__":
    main()
