"""The 3DCor network: a sparse ResUNet backbone shared by object and scene, SPN and OSCN heads.

- Backbone: a U-Net of residual blocks on :mod:`.sparse` convolutions (the paper uses
  MinkowskiEngine's ResUNet14 with 64..512 channels and C = 512 output features; the CPU
  default here is narrower, see :class:`Cor3DConfig`). Normalisation is a per-voxel
  LayerNorm, which behaves the same in training and inference and with batches of one.
- SPN: a residual MLP on [mean-pooled object feature || scene voxel feature] -> one logit per
  scene voxel (is it the object?).
- OSCN: a residual MLP on [object voxel feature || scene voxel feature] -> one logit per pair
  (do they correspond?).

Input per voxel: XYZ relative to the cloud's centroid (decimetres; zeros with
``xyz_input=False``) and RGB in [-0.5, 0.5].
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from u6d_bench.baselines.cor3d._torch import require_torch
from u6d_bench.baselines.cor3d.cloud import VoxelCloud
from u6d_bench.baselines.cor3d.sparse import DownConv3d, SubMConv3d, UpConv3d, VoxelGrid
from u6d_bench.errors import U6DError

torch = require_torch()
nn = torch.nn

CHECKPOINT_FORMAT = "u6d-3dcor"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class Cor3DConfig:
    """Architecture and preprocessing of a 3DCor model (stored in every checkpoint).

    Parameters
    ----------
    widths : tuple of int
        Channels of each encoder level (one stride-2 step between levels).
    feat_dim : int
        C, the per-voxel feature size the heads see.
    head_hidden : int
        Hidden width of the SPN and OSCN residual MLPs.
    head_blocks : int
        Residual blocks per head.
    voxel_m : float
        Voxel size of the input clouds, metres (the paper: 0.002).
    use_rgb : bool
        Feed RGB (else zeros in its place).
    xyz_input : bool
        Feed each voxel's position relative to the cloud's centroid (else zeros in its
        place: the features then depend on the local geometry and colour only). Not in the
        paper; False removes a shortcut of crop-trained models (the target sits near the
        crop's centre in training, anywhere in the frame at inference).
    """

    widths: tuple[int, ...] = (16, 32, 64, 64)
    feat_dim: int = 64
    head_hidden: int = 128
    head_blocks: int = 2
    voxel_m: float = 0.005
    use_rgb: bool = True
    xyz_input: bool = True

    @classmethod
    def from_dict(cls, d: dict) -> Cor3DConfig:
        known = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        if "widths" in kw:
            kw["widths"] = tuple(int(w) for w in kw["widths"])
        return cls(**kw)


#: The paper's sizes (ResUNet14-like widths, C = 512, 2 mm voxels): for a GPU.
PAPER_CONFIG = Cor3DConfig(
    widths=(64, 128, 256, 512), feat_dim=512, head_hidden=512, head_blocks=3, voxel_m=0.002
)


class _Norm(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.ln = nn.LayerNorm(c)

    def forward(self, x):
        return self.ln(x)


class ResBlock(nn.Module):
    """Two submanifold 3x3x3 convolutions with a residual connection."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv1 = SubMConv3d(c_in, c_out)
        self.norm1 = _Norm(c_out)
        self.conv2 = SubMConv3d(c_out, c_out)
        self.norm2 = _Norm(c_out)
        self.skip = None if c_in == c_out else nn.Linear(c_in, c_out, bias=False)

    def forward(self, x, grid: VoxelGrid):
        h = torch.relu(self.norm1(self.conv1(x, grid)))
        h = self.norm2(self.conv2(h, grid))
        return torch.relu(h + (x if self.skip is None else self.skip(x)))


class ResUNet(nn.Module):
    """Sparse residual U-Net: (N, c_in) voxel features -> (N, feat_dim) at the same voxels."""

    def __init__(self, c_in: int, widths: tuple[int, ...], feat_dim: int):
        super().__init__()
        w = list(widths)
        self.stem = SubMConv3d(c_in, w[0])
        self.stem_norm = _Norm(w[0])
        self.enc0 = ResBlock(w[0], w[0])
        self.downs = nn.ModuleList(DownConv3d(w[i - 1], w[i]) for i in range(1, len(w)))
        self.down_norms = nn.ModuleList(_Norm(w[i]) for i in range(1, len(w)))
        self.encs = nn.ModuleList(ResBlock(w[i], w[i]) for i in range(1, len(w)))
        self.ups = nn.ModuleList(UpConv3d(w[i], w[i - 1]) for i in range(1, len(w)))
        self.up_norms = nn.ModuleList(_Norm(w[i - 1]) for i in range(1, len(w)))
        self.decs = nn.ModuleList(ResBlock(2 * w[i - 1], w[i - 1]) for i in range(1, len(w)))
        self.head = nn.Linear(w[0], feat_dim)

    def forward(self, feats, grid: VoxelGrid):
        grids = [grid]
        x = torch.relu(self.stem_norm(self.stem(feats, grid)))
        x = self.enc0(x, grid)
        skips = [x]
        for down, norm, enc in zip(self.downs, self.down_norms, self.encs):
            g = grids[-1]
            x = torch.relu(norm(down(x, g)))
            grids.append(g.coarse())
            x = enc(x, grids[-1])
            skips.append(x)
        for i in range(len(self.ups) - 1, -1, -1):
            fine = grids[i]
            x = torch.relu(self.up_norms[i](self.ups[i](x, fine)))
            x = self.decs[i](torch.cat([x, skips[i]], dim=1), fine)
        return self.head(x)


class ResMLP(nn.Module):
    """Residual MLP: Linear -> n x (LayerNorm, ReLU, Linear, ReLU, Linear, +) -> Linear(1)."""

    def __init__(self, c_in: int, hidden: int, n_blocks: int):
        super().__init__()
        self.inp = nn.Linear(c_in, hidden)
        self.blocks = nn.ModuleList(
            nn.Sequential(
                nn.LayerNorm(hidden),
                nn.ReLU(),
                nn.Linear(hidden, hidden),
                nn.ReLU(),
                nn.Linear(hidden, hidden),
            )
            for _ in range(n_blocks)
        )
        self.out = nn.Sequential(nn.LayerNorm(hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, x):
        return self._rest(self.inp(x))

    def forward_pairs(self, a, b, ia, ib):
        """``forward(cat([a[ia], b[ib]], 1))`` without building the concatenation.

        The first layer is linear, so it is applied once per row of ``a`` and ``b`` and
        the pairs only add the two projections: exact, and far cheaper for many pairs.
        """
        ca = a.shape[1]
        pa = a @ self.inp.weight[:, :ca].T
        pb = b @ self.inp.weight[:, ca:].T + self.inp.bias
        return self._rest(pa[ia] + pb[ib])

    def _rest(self, h):
        for b in self.blocks:
            h = h + b(h)
        return self.out(h).squeeze(-1)


class Cor3DNet(nn.Module):
    """Backbone + SPN + OSCN (see the module docstring)."""

    IN_CHANNELS = 6

    def __init__(self, config: Cor3DConfig | None = None):
        super().__init__()
        self.config = config or Cor3DConfig()
        c = self.config
        self.backbone = ResUNet(self.IN_CHANNELS, c.widths, c.feat_dim)
        self.spn = ResMLP(2 * c.feat_dim, c.head_hidden, c.head_blocks)
        self.oscn = ResMLP(2 * c.feat_dim, c.head_hidden, c.head_blocks)

    # --------------------------------------------------------------- inputs
    def encode_inputs(self, cloud: VoxelCloud):
        """Voxel coordinates and input features of one voxelised cloud.

        Parameters
        ----------
        cloud : VoxelCloud
            Voxels of size ``config.voxel_m`` (:func:`~.cloud.voxelize`).

        Returns
        -------
        coords : (V, 3) int64 torch tensor; feats : (V, 6) float32 torch tensor.
        """
        xyz = cloud.xyz
        centred = (xyz - xyz.mean(axis=0)) * 10.0 if len(xyz) else xyz
        if not self.config.xyz_input:
            centred = np.zeros_like(xyz)
        if cloud.rgb is None or not self.config.use_rgb:
            col = np.zeros_like(xyz)
        else:
            col = cloud.rgb - 0.5
        feats = np.concatenate([centred, col], axis=1).astype(np.float32)
        return torch.from_numpy(np.ascontiguousarray(cloud.coords)), torch.from_numpy(feats)

    def embed(self, clouds):
        """Run the backbone on several clouds at once.

        Parameters
        ----------
        clouds : list of (coords (N_i, 3) int64, feats (N_i, 6) float32) torch tensors
            One voxel per row (unique coordinates within each cloud).

        Returns
        -------
        list of (N_i, feat_dim) feature tensors, in input order.
        """
        dev = self.backbone.head.weight.device
        coords = torch.cat(
            [
                torch.cat([torch.full((len(c), 1), b, dtype=torch.int64), c], dim=1)
                for b, (c, _) in enumerate(clouds)
            ]
        ).to(dev)
        feats = torch.cat([f for _, f in clouds]).to(dev)
        out = self.backbone(feats, VoxelGrid(coords))
        return list(torch.split(out, [len(c) for c, _ in clouds]))

    # --------------------------------------------------------------- heads
    def seg_logits(self, obj_feat, scene_feat):
        """SPN: (Ns,) logits that each scene voxel belongs to the object."""
        pooled = obj_feat.mean(dim=0, keepdim=True).expand(len(scene_feat), -1)
        return self.spn(torch.cat([pooled, scene_feat], dim=1))

    def pair_logits(self, obj_feat, scene_feat, obj_idx, scene_idx):
        """OSCN: (P,) logits that object voxel ``obj_idx[k]`` matches ``scene_idx[k]``."""
        return self.oscn.forward_pairs(obj_feat, scene_feat, obj_idx, scene_idx)


def save_checkpoint(path, net: Cor3DNet, *, meta: dict | None = None, extra: dict | None = None):
    """Write a checkpoint: format tag, config, weights, metadata (and training state)."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": asdict(net.config),
        "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        # plain JSON types only, so that torch.load(weights_only=True) reads it back
        "meta": json.loads(json.dumps(dict(meta or {}), default=str)),
    }
    payload.update(extra or {})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def read_checkpoint(path) -> dict:
    """The raw checkpoint dict, checked; U6DError for a missing or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise U6DError(
            "3dcor checkpoint not found",
            path=path,
            hint="train one with `u6d-train --method 3dcor --data DIR -o model.pt`, or omit "
            "--weights to use the shipped one.",
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise U6DError(f"cannot read the 3dcor checkpoint: {e}", path=path) from e
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise U6DError(
            "not a 3dcor checkpoint (no 'u6d-3dcor' format tag)",
            path=path,
            hint="use a file written by `u6d-train --method 3dcor`.",
        )
    if payload.get("version", 0) > CHECKPOINT_VERSION:
        raise U6DError(
            f"checkpoint format version {payload['version']} is newer than this u6d-bench "
            f"reads ({CHECKPOINT_VERSION})",
            path=path,
            hint="upgrade u6d-bench.",
        )
    return payload


def load_model(path, device: str = "cpu") -> tuple[Cor3DNet, dict]:
    """Rebuild the network from a checkpoint, in eval mode. Returns (net, meta)."""
    payload = read_checkpoint(path)
    net = Cor3DNet(Cor3DConfig.from_dict(payload["config"]))
    try:
        net.load_state_dict(payload["state_dict"])
    except RuntimeError as e:
        raise U6DError(f"checkpoint weights do not fit its config: {e}", path=path) from e
    net.eval()
    return net.to(device), dict(payload.get("meta", {}))
