"""3DCor loss and training loop: Adam, checkpoints, resume, a loss log (CSV) and its plot.

Loss of one sample (the paper): ``(1 - lam) L_seg + lam L_cor``, both binary cross-entropy,
L_seg over every scene voxel (SPN), L_cor over the k1 positive and k2 negative pairs
(OSCN). The paper's text puts ``lam = 0.6`` on the matching term; the authors' released
code weights segmentation 0.6 and matching 0.4. ``lam`` is an option; 0.6 (the paper's
text) is the default.

Not in the paper (options, off by default): ``seg_other_weight`` weights the scene voxels
that show *another* object of the frame (hard negatives: in a pile the table is easy, the
neighbours are not) and ``seg_pos_weight`` the target's voxels in L_seg, which then is the
weighted mean ``sum(w l) / sum(w)``; the log's ``seg_iou`` is the IoU of the voxels with
logit > 0 and the target's.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from u6d_bench.baselines.cor3d._torch import require_torch
from u6d_bench.baselines.cor3d.data import (
    Sample,
    SampleOptions,
    TrainFrame,
    TrainObject,
    draw_samples,
)
from u6d_bench.baselines.cor3d.network import (
    Cor3DConfig,
    Cor3DNet,
    read_checkpoint,
    save_checkpoint,
)
from u6d_bench.errors import U6DError

torch = require_torch()
F = torch.nn.functional

LOG_COLUMNS = ("step", "loss", "seg_loss", "cor_loss", "seg_acc", "cor_acc", "seg_iou",
               "seconds")


@dataclass(frozen=True)
class TrainOptions:
    """Training hyper-parameters (the paper's where it gives them)."""

    steps: int = 2000
    batch_size: int = 2
    lr: float = 1e-3
    lam: float = 0.6
    seed: int = 0
    checkpoint_every: int = 100
    max_minutes: float = math.inf
    device: str = "cpu"
    samples: SampleOptions = field(default_factory=SampleOptions)
    #: L_seg weight of voxels showing another object (hard negatives; 1: the paper's BCE)
    seg_other_weight: float = 1.0
    #: L_seg weight of the target's voxels (1: the paper's BCE)
    seg_pos_weight: float = 1.0


def seg_weights(s: Sample, other_weight: float = 1.0, pos_weight: float = 1.0) -> np.ndarray:
    """Per-voxel L_seg weights of a sample: 1, ``pos_weight`` on the target, ``other_weight``
    on other objects (those are 1 where the sample has no ``other`` labels)."""
    w = np.ones(len(s.seg), dtype=np.float32)
    if s.other is not None and other_weight != 1.0:
        w[s.other > 0] = other_weight
    if pos_weight != 1.0:
        w[s.seg > 0] = pos_weight
    return w


def sample_loss(
    net: Cor3DNet,
    batch: list[Sample],
    lam: float,
    device: str = "cpu",
    *,
    seg_other_weight: float = 1.0,
    seg_pos_weight: float = 1.0,
):
    """Mean loss over a batch and its parts: (loss tensor, dict of floats).

    With both weights 1 L_seg is the plain mean BCE (bit-identical to earlier versions).
    """
    clouds = []
    for s in batch:
        clouds.append(net.encode_inputs(s.scene))
        clouds.append(net.encode_inputs(s.obj))
    feats = net.embed(clouds)
    total, seg_sum, cor_sum, seg_acc, cor_acc, n_cor = 0.0, 0.0, 0.0, 0.0, 0.0, 0
    seg_iou = 0.0
    weighted = seg_other_weight != 1.0 or seg_pos_weight != 1.0
    for i, s in enumerate(batch):
        f_scene, f_obj = feats[2 * i], feats[2 * i + 1]
        seg_t = torch.from_numpy(s.seg).to(device)
        seg_logit = net.seg_logits(f_obj, f_scene)
        if weighted:
            w = torch.from_numpy(seg_weights(s, seg_other_weight, seg_pos_weight)).to(device)
            per = F.binary_cross_entropy_with_logits(seg_logit, seg_t, reduction="none")
            l_seg = (per * w).sum() / w.sum()
        else:
            l_seg = F.binary_cross_entropy_with_logits(seg_logit, seg_t)
        pred = (seg_logit > 0).float()
        seg_acc += float((pred == seg_t).float().mean())
        union = float(((pred + seg_t) > 0).float().sum())
        seg_iou += float((pred * seg_t).sum()) / union if union else 1.0
        loss = (1.0 - lam) * l_seg
        if len(s.pair_label):
            lab = torch.from_numpy(s.pair_label).to(device)
            pl = net.pair_logits(
                f_obj,
                f_scene,
                torch.from_numpy(s.obj_idx).to(device),
                torch.from_numpy(s.scene_idx).to(device),
            )
            l_cor = F.binary_cross_entropy_with_logits(pl, lab)
            loss = loss + lam * l_cor
            cor_sum += float(l_cor.detach())
            cor_acc += float(((pl > 0).float() == lab).float().mean())
            n_cor += 1
        total = total + loss
        seg_sum += float(l_seg.detach())
    n = len(batch)
    parts = {
        "seg_loss": seg_sum / n,
        "cor_loss": cor_sum / max(n_cor, 1),
        "seg_acc": seg_acc / n,
        "cor_acc": cor_acc / max(n_cor, 1),
        "seg_iou": seg_iou / n,
    }
    return total / n, parts


def resume_path(out: Path) -> Path:
    """Where the full training state of ``out`` is kept (for ``--resume``)."""
    return out.with_name(out.name + ".resume")


def log_paths(out: Path) -> tuple[Path, Path]:
    """The loss log (CSV) and loss-curve (PNG) written beside ``out``."""
    stem = out.with_suffix("")
    return stem.with_name(stem.name + "_loss.csv"), stem.with_name(stem.name + "_loss.png")


@dataclass(frozen=True)
class TrainResult:
    path: Path
    steps: int
    seconds: float
    log_csv: Path
    log_png: Path | None
    final: dict


def train(
    frames: list[TrainFrame],
    objects: Mapping[int, TrainObject],
    out: str | Path,
    *,
    config: Cor3DConfig | None = None,
    options: TrainOptions | None = None,
    resume: bool = False,
    meta: dict | None = None,
    progress: Callable[[int, dict], None] | None = None,
    init: str | Path | None = None,
    xyz_input: bool | None = None,
) -> TrainResult:
    """Train 3DCor and write the model to ``out`` (plus resume state, loss CSV and PNG).

    Parameters
    ----------
    frames, objects
        Training data (:mod:`.data`).
    out : path
        The model file (weights + config + ``meta``; what ``u6d-predict --weights`` reads).
    config : Cor3DConfig
        Architecture (ignored on resume: the saved one is used).
    options : TrainOptions
    resume : bool
        Continue from ``<out>.resume`` (weights, optimiser, step, random state, log, and
        the run's own sampling/loss options; ``config`` and those options are ignored).
    meta : dict
        Recorded in the checkpoint (data, command, ...).
    progress : callable(step, parts), optional
        Called after every step.
    init : path, optional
        Start (step 0, fresh optimiser) from the weights of this checkpoint, with its
        architecture (``config`` is ignored); not with ``resume``, whose state wins.
    xyz_input : bool, optional
        Override the architecture's ``xyz_input`` (also that of ``init``; a model
        fine-tuned from a checkpoint without positions keeps all its weights, the stem's
        position inputs are then fed zeros). Ignored on resume.
    """
    opt = options or TrainOptions()
    out = Path(out)
    if not frames:
        raise U6DError("no training frames", hint="give --data folders with training scenes.")
    if not objects:
        raise U6DError("no training objects")
    if opt.device.startswith("cuda") and not torch.cuda.is_available():
        raise U6DError(
            "--device cuda asked for, but torch sees no CUDA device",
            hint="use --device cpu (the default).",
        )
    state_file = resume_path(out)
    csv_path, png_path = log_paths(out)
    torch.manual_seed(opt.seed)
    rng = np.random.default_rng(opt.seed)
    step, elapsed = 0, 0.0
    rows: list[dict] = []
    if resume:
        if not state_file.is_file():
            raise U6DError(
                "nothing to resume: no training state beside the output",
                path=state_file,
                hint="start without --resume.",
            )
        payload = read_checkpoint(state_file)
        config = Cor3DConfig.from_dict(payload["config"])
    init_payload = None
    if init is not None and not resume:
        init_payload = read_checkpoint(init)
        config = Cor3DConfig.from_dict(init_payload["config"])
    config = config or Cor3DConfig()
    if xyz_input is not None and not resume:
        config = replace(config, xyz_input=bool(xyz_input))
    net = Cor3DNet(config).to(opt.device)
    if init_payload is not None:
        try:
            net.load_state_dict(init_payload["state_dict"])
        except RuntimeError as e:
            raise U6DError(f"checkpoint weights do not fit its config: {e}", path=init) from e
        meta = {**(meta or {}), "init": str(init),
                "init_steps": init_payload.get("meta", {}).get("steps")}
    optim = torch.optim.Adam(net.parameters(), lr=opt.lr)
    if resume:
        net.load_state_dict(payload["state_dict"])
        optim.load_state_dict(payload["optimizer"])
        step = int(payload["step"])
        elapsed = float(payload["seconds"])
        rng.bit_generator.state = json.loads(payload["numpy_rng"])
        torch.set_rng_state(payload["torch_rng"])
        rows = _read_log(csv_path)[:step]
    samples_opt = SampleOptions(**{**asdict(opt.samples), "voxel_m": net.config.voxel_m})
    if resume:
        # the run continues as it started: its sampling and loss options win over the new
        # ones (only steps, max_minutes, checkpoint_every and device may change)
        saved = payload.get("meta", {}).get("train_options", {})
        known = set(SampleOptions.__dataclass_fields__)
        samples_opt = SampleOptions(**{k: v for k, v in saved.get("samples", {}).items()
                                       if k in known})
        opt = replace(opt, lam=saved.get("lam", opt.lam), lr=saved.get("lr", opt.lr),
                      batch_size=saved.get("batch_size", opt.batch_size),
                      seed=saved.get("seed", opt.seed), samples=samples_opt,
                      seg_other_weight=saved.get("seg_other_weight", 1.0),
                      seg_pos_weight=saved.get("seg_pos_weight", 1.0))
    meta = {**(meta or {}), "train_options": {**asdict(opt), "samples": asdict(samples_opt)}}

    def save(final: bool):
        m = {**meta, "steps": step, "train_seconds": round(elapsed, 1)}
        save_checkpoint(out, net, meta=m)
        if not final:
            save_checkpoint(
                state_file,
                net,
                meta=m,
                extra={
                    "optimizer": optim.state_dict(),
                    "step": step,
                    "seconds": elapsed,
                    "numpy_rng": json.dumps(rng.bit_generator.state),
                    "torch_rng": torch.get_rng_state(),
                },
            )
        _write_log(csv_path, rows)

    net.train()
    t_start = time.perf_counter() - elapsed
    while step < opt.steps:
        if (time.perf_counter() - t_start) / 60.0 > opt.max_minutes:
            break
        batch = draw_samples(frames, objects, opt.batch_size, samples_opt, rng)
        loss, parts = sample_loss(net, batch, opt.lam, opt.device,
                                  seg_other_weight=opt.seg_other_weight,
                                  seg_pos_weight=opt.seg_pos_weight)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        step += 1
        elapsed = time.perf_counter() - t_start
        row = {"step": step, "loss": float(loss.detach()), **parts}
        rows.append({**row, "seconds": round(elapsed, 2)})
        if progress is not None:
            progress(step, rows[-1])
        if step % opt.checkpoint_every == 0:
            save(final=False)
    save(final=False)
    save(final=True)
    png = plot_log(csv_path, png_path)
    return TrainResult(out, step, elapsed, csv_path, png, rows[-1] if rows else {})


def _write_log(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=LOG_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    tmp.replace(path)


def _read_log(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return [
            # columns an older log lacks are left out of its rows
            {k: (int(v) if k == "step" else float(v)) for k, v in r.items() if v not in ("", None)}
            for r in csv.DictReader(fh)
        ]


def plot_log(csv_path: Path, png_path: Path) -> Path | None:
    """Loss curves (total, segmentation, correspondence; smoothed) as a PNG."""
    rows = _read_log(csv_path)
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["step"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    win = max(1, len(rows) // 50)
    for key in ("loss", "seg_loss", "cor_loss"):
        y = np.array([r[key] for r in rows])
        ys = np.convolve(y, np.ones(win) / win, mode="valid")
        ax.plot(steps[win - 1 :], ys, label=key)
    ax.set_xlabel("step")
    ax.set_ylabel("BCE")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title("3DCor training loss")
    fig.tight_layout()
    fig.savefig(png_path)
    plt.close(fig)
    return png_path
