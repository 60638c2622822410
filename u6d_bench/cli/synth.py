"""`u6d-bench synth`: generate the synthetic benchmark as a BOP-layout tree."""

from __future__ import annotations

import time

import click

from u6d_bench.cli._common import friendly_errors


def _preset_help() -> str:
    """The --preset help, read from PRESETS (scenes x frames, image size, objects)."""
    from u6d_bench.datasets.synth.objects import object_ids
    from u6d_bench.datasets.synth.presets import PRESETS

    notes = {
        "tiny": ", the default benchmark",
        "clutter": ": GraspNet-like piles of textured objects, settled by MuJoCo",
        "clutter-tiny": ": clutter's piles at tiny's size",
    }
    parts = [
        f"{name} ({p.scenes} scenes x {p.frames} frames, {p.size[0]}x{p.size[1]}, "
        f"{p.objects[0]}-{p.objects[1]} objects drawn per scene{notes.get(name, '')})"
        for name, p in PRESETS.items()
    ]
    n = len(object_ids("novel"))
    return ("; ".join(parts) + f". Draws are capped at the object set's size (novel: {n} "
            f"objects, so a clutter pile of novel objects holds 8-{n}).")


@click.command("synth")
@click.option(
    "--preset",
    default="tiny",
    show_default=True,
    help=_preset_help(),
)
@click.option("--seed", default=0, show_default=True, type=int, help="Same seed, same bytes.")
@click.option(
    "--objects",
    "object_set",
    default="novel",
    show_default=True,
    help="Object set: novel (unseen test objects), train, or all.",
)
@click.option(
    "--camera",
    default="realsense",
    show_default=True,
    help="realsense or kinect: GraspNet's intrinsics and that sensor's noise model.",
)
@click.option("--no-noise", is_flag=True, help="Perfect depth and noiseless colour.")
@click.option("--scenes", type=int, default=None, help="Override the preset's scene count.")
@click.option("--frames", type=int, default=None, help="Override the frames per scene.")
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Scenes rendered in parallel processes (same bytes for any count).",
)
@click.option(
    "-o",
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False),
    help="New or empty folder (an earlier synthetic tree there is replaced).",
)
@click.option(
    "--layout",
    type=click.Choice(["auto", "pile", "packed", "rules"]),
    default="auto",
    show_default=True,
    help="auto: the preset's (clutter presets: a MuJoCo-settled pile, or 'packed' without "
    "MuJoCo); pile: require MuJoCo; packed: stable poses, footprints touching; rules: "
    "stable poses, footprints apart.",
)
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
@friendly_errors
def synth(preset, seed, object_set, camera, no_noise, scenes, frames, workers, layout, out_dir,
          quiet):
    """Render RGB-D frames of objects resting on a table and write a BOP tree.

    The tree (models/ with models_info.json, <split>/<scene>/scene_gt.json,
    scene_camera.json, scene_gt_info.json, rgb/, depth/, mask/, mask_visib/, and
    u6d_synth.json) is read by `u6d-bench build synthetic DIR` and by BOP tools.
    See docs/synthetic.md for the objects, the renderer and the sensor noise model.

    \b
      u6d-bench synth --preset tiny --seed 0 --objects novel -o synth/
      u6d-bench build synthetic synth/ -o synthetic.u6d --register
    """
    from u6d_bench.datasets.synth import make_synthetic

    t0 = time.perf_counter()
    say = None if quiet else (lambda line: click.echo(line, err=True))
    path = make_synthetic(
        out_dir,
        preset=preset,
        seed=seed,
        object_set=object_set,
        camera=camera,
        noise=not no_noise,
        scenes=scenes,
        frames=frames,
        workers=workers,
        progress=say,
        layout=layout,
    )
    click.echo(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
