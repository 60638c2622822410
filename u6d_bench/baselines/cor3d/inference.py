"""3DCor inference: segment the object (SPN), sample pairs, score them (OSCN), PROSAC.

Per frame the scene is back-projected, voxelised and embedded once; per object:

1. SPN probabilities per scene voxel -> the paper's post-processing (:mod:`.segment`:
   heatmap image, Gaussian smoothing, Otsu, largest-mass component) -> the object's voxels
   (an instance mask, when given, replaces this step);
2. ``n_pairs`` random (object voxel, segmented scene voxel) pairs (the paper: 102,400),
   OSCN confidences, those above ``confidence`` (0.8) kept (the best ``min_matches`` if
   fewer pass);
3. PROSAC (:func:`u6d_bench.baselines.prosac.prosac`, inlier threshold 0.01 m), most
   confident pairs first; when no hypothesis passes PROSAC's non-randomness test, the
   fallback is the segment's centroid with the identity rotation (score x 0.01);
4. optionally (``refine_icp``, off by default: not in the paper) point-to-plane ICP of that
   pose on the segmented scene voxels.

Symmetric objects: the network was trained with orbit-aware positives, so a scene point's
confident partners spread over the symmetric copies of its model point. Any consistent
subset gives a pose equivalent to the truth under the object's symmetry; PROSAC finds one
such subset, and is given ``max_iters`` times min(group order, ``sym_iter_cap``) samples
because a random 3-sample mixes copies more often.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from u6d_bench.baselines.cor3d._torch import require_torch
from u6d_bench.baselines.cor3d.cloud import VoxelCloud, colours_at, voxelize
from u6d_bench.baselines.cor3d.network import Cor3DNet
from u6d_bench.baselines.cor3d.segment import segment_from_heatmap
from u6d_bench.baselines.model import ModelCloud
from u6d_bench.baselines.prosac import prosac
from u6d_bench.baselines.scene import backproject
from u6d_bench.geometry.registration import icp_point_to_plane
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

torch = require_torch()


@dataclass(frozen=True)
class InferenceOptions:
    """Inference settings (metres, pixels)."""

    n_pairs: int = 20480
    confidence: float = 0.8
    min_matches: int = 64
    prosac_threshold_m: float = 0.01
    max_iters: int = 2000
    sym_iter_cap: int = 8
    max_depth_m: float = 2.0
    sigma_px: float = 2.0
    min_component_px: int = 80
    chunk: int = 32768
    #: not in the paper: point-to-plane ICP of the PROSAC pose on the segmented points
    refine_icp: bool = False
    icp_iterations: int = 30
    #: the paper's ablation "3DCor without SPN": every scene voxel is the segment
    no_spn: bool = False


@dataclass(frozen=True, eq=False)
class ObjectEmbedding:
    """An object's voxels (model frame) and their backbone features."""

    obj_id: int
    cloud: VoxelCloud
    feat: object  # (No, C) torch tensor
    spec: SymmetrySpec
    model: ModelCloud | None = None  # for the optional ICP refinement


@dataclass(frozen=True, eq=False)
class SceneEmbedding:
    """A frame's voxels, the pixel of every back-projected point, and features."""

    cloud: VoxelCloud
    pixels: np.ndarray  # (N, 2) (u, v) of every point; cloud.inverse maps them to voxels
    shape: tuple[int, int]
    feat: object  # (Vs, C) torch tensor


@dataclass(frozen=True)
class PoseResult:
    R: np.ndarray
    t: np.ndarray
    score: float
    n_segmented: int
    n_matches: int
    n_inliers: int
    #: the segmented scene voxels (indices into the scene cloud): the 2D stage
    segment: np.ndarray | None = None


class Cor3DPredictor:
    """A trained network plus the inference pipeline (see the module docstring)."""

    def __init__(self, net: Cor3DNet, options: InferenceOptions | None = None):
        self.net = net.eval()
        self.opt = options or InferenceOptions()
        self.device = next(net.parameters()).device

    @torch.no_grad()
    def embed_object(self, obj_id: int, xyz: np.ndarray, rgb, spec: SymmetrySpec):
        cloud = voxelize(xyz, self.net.config.voxel_m, rgb)
        (feat,) = self.net.embed([self.net.encode_inputs(cloud)])
        model = ModelCloud.from_points(cloud.xyz) if len(cloud) >= 4 else None
        return ObjectEmbedding(int(obj_id), cloud, feat, spec, model)

    @torch.no_grad()
    def embed_scene(self, rgb: np.ndarray | None, depth_m: np.ndarray, K: np.ndarray):
        pts, pix = backproject(depth_m, K, max_depth_m=self.opt.max_depth_m)
        cloud = voxelize(pts, self.net.config.voxel_m, colours_at(rgb, pix))
        if len(cloud) == 0:
            return SceneEmbedding(cloud, pix, depth_m.shape, None)
        (feat,) = self.net.embed([self.net.encode_inputs(cloud)])
        return SceneEmbedding(cloud, pix, tuple(depth_m.shape), feat)

    @torch.no_grad()
    def segment(self, obj: ObjectEmbedding, scene: SceneEmbedding, mask=None) -> np.ndarray:
        """Scene voxels of the object: (Vs,) bool (from ``mask`` (H, W) when given)."""
        n = len(scene.cloud)
        if self.opt.no_spn and mask is None:
            return np.ones(n, dtype=bool)
        if mask is not None:
            on = np.asarray(mask, dtype=bool)[scene.pixels[:, 1], scene.pixels[:, 0]]
        else:
            prob = torch.sigmoid(self.net.seg_logits(obj.feat, scene.feat)).cpu().numpy()
            on = segment_from_heatmap(
                prob[scene.cloud.inverse],
                scene.pixels,
                scene.shape,
                sigma_px=self.opt.sigma_px,
                min_pixels=self.opt.min_component_px,
            )
            if not on.any():  # nothing passed the post-processing: trust the raw heatmap
                return prob > 0.5
        frac = np.bincount(scene.cloud.inverse, on.astype(np.float64), n) / np.maximum(
            np.bincount(scene.cloud.inverse, minlength=n), 1
        )
        return frac > 0.5

    @torch.no_grad()
    def estimate(self, obj: ObjectEmbedding, scene: SceneEmbedding, rng, mask=None):
        """The object's pose in the scene, or None when nothing is found."""
        o = self.opt
        if scene.feat is None or len(obj.cloud) == 0:
            return None
        seg = np.nonzero(self.segment(obj, scene, mask))[0]
        if len(seg) < 3:
            return None
        oi = rng.integers(0, len(obj.cloud), o.n_pairs)
        si = seg[rng.integers(0, len(seg), o.n_pairs)]
        conf = np.empty(o.n_pairs, dtype=np.float32)
        ti, ts = torch.from_numpy(oi).to(self.device), torch.from_numpy(si).to(self.device)
        for a in range(0, o.n_pairs, o.chunk):
            b = a + o.chunk
            logit = self.net.pair_logits(obj.feat, scene.feat, ti[a:b], ts[a:b])
            conf[a:b] = torch.sigmoid(logit).cpu().numpy()
        keep = np.nonzero(conf > o.confidence)[0]
        if len(keep) < o.min_matches:
            keep = np.argsort(-conf, kind="stable")[: o.min_matches]
        src = obj.cloud.xyz[oi[keep]]
        dst = scene.cloud.xyz[si[keep]]
        order = (1 if obj.spec.case == SymmetryCase.NONE
                 else min(_group_order(obj.spec), o.sym_iter_cap))
        res = prosac(
            src,
            dst,
            conf[keep],
            o.prosac_threshold_m,
            max_iters=int(o.max_iters * order),
            seed=rng,
        )
        if res.success and res.n_inliers >= 3:
            score = float(res.n_inliers) / len(keep) * float(np.mean(conf[keep][res.inliers]))
            R, t = res.R, res.t
        else:
            # no consensus beyond chance: the segment's centroid, unrotated, low score
            centre = 0.5 * (obj.cloud.xyz.min(axis=0) + obj.cloud.xyz.max(axis=0))
            R, t = np.eye(3), scene.cloud.xyz[seg].mean(axis=0) - centre
            score = 0.01 * float(np.mean(conf[keep]))
        if o.refine_icp and obj.model is not None:
            R1, t1, _ = icp_point_to_plane(
                scene.cloud.xyz[seg], obj.model, R[None], t[None],
                iterations=o.icp_iterations, max_corr_m=(3 * o.prosac_threshold_m,
                                                          o.prosac_threshold_m),
            )
            R, t = R1[0], t1[0]
        return PoseResult(R, t, score, len(seg), len(keep), res.n_inliers, seg)


def _group_order(spec: SymmetrySpec) -> int:
    return len(spec.R) if spec.case == SymmetryCase.FINITE else 1_000_000
