"""``u6d-train``: train a network baseline (3dcor) on BOP-layout / GraspNet training data."""

from __future__ import annotations

import sys
import time

import click

from u6d_bench.cli._common import friendly_errors, version_option
from u6d_bench.errors import U6DError


def _widths(text: str) -> tuple[int, ...]:
    try:
        w = tuple(int(x) for x in text.split(","))
    except ValueError:
        w = ()
    if not w or min(w) < 1:
        raise U6DError(f"--widths {text!r} is not a comma-separated list of channel counts",
                       hint="e.g. --widths 16,32,64,64")
    return w


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option("u6d-train")
@click.option("--method", "-m", type=click.Choice(["3dcor"]), default="3dcor", show_default=True,
              help="Network to train.")
@click.option("--data", "data", multiple=True, type=click.Path(exists=True, file_okay=False),
              metavar="DIR", help="Training data: `u6d-bench synth --objects train` trees "
              "(BOP layout) or a GraspNet root (its train split). Several may follow.")
@click.argument("more_data", nargs=-1, type=click.Path(exists=True, file_okay=False),
                metavar="[DIR ...]")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Model file to write (also: <out>.resume, <out>_loss.csv, <out>_loss.png).")
@click.option("--steps", type=click.IntRange(min=1), default=2000, show_default=True,
              help="Optimiser steps.")
@click.option("--batch-size", type=click.IntRange(min=1), default=2, show_default=True,
              help="(scene, object) samples per step.")
@click.option("--lr", type=float, default=1e-3, show_default=True, help="Adam learning rate.")
@click.option("--lam", type=click.FloatRange(0, 1), default=0.6, show_default=True,
              help="Loss = (1-lam) L_seg + lam L_cor (paper text 0.6; authors' code 0.4).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every choice.")
@click.option("--voxel", "voxel_m", type=float, default=0.005, show_default=True,
              help="Voxel size, metres (the paper: 0.002).")
@click.option("--widths", default="16,32,64,64", show_default=True,
              help="Encoder channels per level (the paper: 64,128,256,512).")
@click.option("--feat-dim", type=click.IntRange(min=1), default=64, show_default=True,
              help="Per-voxel feature size C (the paper: 512).")
@click.option("--head-hidden", type=click.IntRange(min=1), default=128, show_default=True,
              help="Hidden width of the SPN/OSCN residual MLPs.")
@click.option("--head-blocks", type=click.IntRange(min=0), default=2, show_default=True,
              help="Residual blocks per head.")
@click.option("--no-rgb", is_flag=True, help="Geometry only (RGB inputs zeroed).")
@click.option("--crop", "crop_m", type=float, default=0.2, show_default=True,
              help="Radius of the scene crop around the object, metres.")
@click.option("--k1", type=click.IntRange(min=0), default=100, show_default=True,
              help="Positive pairs per sample.")
@click.option("--k2", type=click.IntRange(min=0), default=600, show_default=True,
              help="Negative pairs per sample.")
@click.option("--crop-shift", "crop_shift_m", type=click.FloatRange(min=0), default=0.05,
              show_default=True, help="The crop's centre moves from the object's origin by up "
              "to this much per axis, metres.")
@click.option("--seg-other-weight", type=click.FloatRange(min=0), default=1.0,
              show_default=True, help="L_seg weight of voxels showing other objects (hard "
              "negatives; not in the paper; needs instance masks).")
@click.option("--seg-pos-weight", type=click.FloatRange(min=0), default=1.0,
              show_default=True, help="L_seg weight of the target's voxels (not in the paper).")
@click.option("--no-xyz", is_flag=True, help="Positions not fed as inputs (zeros; not in the "
              "paper; also applies to an --init model).")
@click.option("--max-frames", type=click.IntRange(min=1), help="Read at most N frames.")
@click.option("--max-minutes", type=float, help="Stop (and save) after this much training.")
@click.option("--checkpoint-every", type=click.IntRange(min=1), default=100, show_default=True,
              help="Save the model and resume state every N steps.")
@click.option("--resume", is_flag=True,
              help="Continue from <output>.resume (its architecture and sampling/loss options).")
@click.option("--init", "init", type=click.Path(exists=True, dir_okay=False),
              help="Start from this checkpoint's weights and architecture (fine-tuning; "
              "ignored with --resume).")
@click.option("--device", default="cpu", show_default=True,
              help="cpu, cuda or cuda:N (CUDA when torch sees a GPU).")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True,
              help="CPU threads of torch (more than the free cores makes OpenMP spin: slower).")
@click.option("--progress/--no-progress", default=True, help="Progress bar on stderr.")
@friendly_errors
def main(method, data, more_data, output, steps, batch_size, lr, lam, seed, voxel_m, widths,
         feat_dim, head_hidden, head_blocks, no_rgb, crop_m, crop_shift_m, seg_other_weight,
         seg_pos_weight, no_xyz, k1, k2, max_frames, max_minutes, checkpoint_every, resume,
         init, device, threads, progress):
    """Train 3DCor and write its checkpoint (used by u6d-predict -O weights=PATH).

    \b
    Example:
      u6d-bench synth --preset small --objects train --seed 11 -o synth_train
      u6d-train --method 3dcor --data synth_train -o model.pt --steps 2000
    """
    from u6d_bench.baselines.cor3d._torch import require_torch

    torch = require_torch()
    torch.set_num_threads(threads)
    from u6d_bench.baselines.cor3d.data import SampleOptions, load_training_data
    from u6d_bench.baselines.cor3d.network import Cor3DConfig
    from u6d_bench.baselines.cor3d.training import TrainOptions, train

    roots = list(data) + list(more_data)
    if not roots:
        raise U6DError("no training data", hint="give --data DIR [DIR ...]")
    config = Cor3DConfig(widths=_widths(widths), feat_dim=feat_dim, head_hidden=head_hidden,
                         head_blocks=head_blocks, voxel_m=voxel_m, use_rgb=not no_rgb,
                         xyz_input=not no_xyz)
    if resume or init:  # the data are read at the resumed / initial model's voxel size
        from pathlib import Path

        from u6d_bench.baselines.cor3d.network import read_checkpoint
        from u6d_bench.baselines.cor3d.training import resume_path

        state = resume_path(Path(output))
        if resume and state.is_file():
            voxel_m = float(read_checkpoint(state)["config"]["voxel_m"])
        elif init:
            voxel_m = float(read_checkpoint(init)["config"]["voxel_m"])
    t0 = time.perf_counter()
    click.echo(f"reading {', '.join(roots)} ...", err=True)
    frames, objects = load_training_data(roots, voxel_m=voxel_m, max_frames=max_frames)
    click.echo(f"{len(frames)} frames, {len(objects)} objects "
               f"({time.perf_counter() - t0:.0f} s)", err=True)
    options = TrainOptions(
        steps=steps, batch_size=batch_size, lr=lr, lam=lam, seed=seed,
        checkpoint_every=checkpoint_every,
        max_minutes=float("inf") if max_minutes is None else max_minutes, device=device,
        samples=SampleOptions(voxel_m=voxel_m, crop_m=crop_m, k1=k1, k2=k2,
                              crop_shift_m=crop_shift_m),
        seg_other_weight=seg_other_weight, seg_pos_weight=seg_pos_weight,
    )
    meta = {
        "command": " ".join(["u6d-train"] + sys.argv[1:]),
        "data": roots,
        "n_frames": len(frames),
        "obj_ids": sorted(objects),
        "torch": str(torch.__version__),
    }
    bar = None
    if progress:
        bar = click.progressbar(length=steps, label="training", file=sys.stderr,
                                show_eta=True, show_pos=True)
        bar.__enter__()

    def report(step, row):
        if bar is not None:
            bar.label = (f"loss {row['loss']:.3f} (seg {row['seg_loss']:.3f} "
                         f"cor {row['cor_loss']:.3f})")
            bar.update(step - bar.pos)

    try:
        res = train(frames, objects, output, config=config, options=options, resume=resume,
                    meta=meta, progress=report, init=init if not resume else None,
                    xyz_input=False if no_xyz else None)
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    click.echo(f"wrote {res.path} after {res.steps} steps, {res.seconds / 60:.1f} min; "
               f"loss log {res.log_csv}" + (f", curve {res.log_png}" if res.log_png else ""))


if __name__ == "__main__":  # pragma: no cover
    main()
