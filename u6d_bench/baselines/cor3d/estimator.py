"""The ``3dcor`` estimator: :class:`Cor3DPredictor` behind the benchmark's Estimator interface.

``u6d-predict --method 3dcor`` uses the checkpoint shipped in ``weights/`` unless
``-O weights=PATH`` names another (nothing is downloaded). Options (``-O key=value``):
``weights``, ``device`` (cpu / cuda), ``n_pairs``, ``confidence``, ``min_matches``,
``prosac_threshold_m``, ``max_iters``, ``sym_iter_cap``, ``max_depth_m``, ``sigma_px``,
``min_component_px``, ``object_points`` (mesh samples per object), ``use_masks``,
``threads`` (torch CPU threads, default 1), ``refine_icp`` / ``icp_iterations``
(point-to-plane ICP after PROSAC; off by default, it is not part of the paper's method),
``no_spn`` (the paper's ablation "3DCor without SPN": the whole scene replaces the SPN's
segment, pairs and PROSAC run over every scene voxel).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from u6d_bench.baselines.base import Estimator
from u6d_bench.baselines.segments import Segment
from u6d_bench.errors import U6DError
from u6d_bench.records import Estimate, Frame, ObjectModel

#: The checkpoint ``u6d-predict --method 3dcor`` uses by default.
#: The shipped default: fine-tuned on procedural shapes in clutter (docs/baselines.md,
#: "Retraining on procedural clutter"); ``weights/cor3d_synth.pt`` is the first checkpoint
#: (12 uniformly coloured training objects, the paper's recipe), kept for comparison.
DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "cor3d_clutter.pt"
FIRST_WEIGHTS = Path(__file__).resolve().parent / "weights" / "cor3d_synth.pt"


class Cor3DEstimator(Estimator):
    """3DCor (Gou et al. 2022): sparse ResUNet + SPN + OSCN + PROSAC, in PyTorch."""

    name: ClassVar[str] = "3dcor"
    extras: ClassVar[tuple[str, ...]] = ("network",)
    requires: ClassVar[tuple[str, ...]] = ("torch",)
    defaults: ClassVar[dict[str, Any]] = {
        "weights": "",
        "device": "cpu",
        "n_pairs": 20480,
        "confidence": 0.8,
        "min_matches": 64,
        "prosac_threshold_m": 0.01,
        "max_iters": 2000,
        "sym_iter_cap": 8,
        "max_depth_m": 2.0,
        "sigma_px": 2.0,
        "min_component_px": 80,
        "object_points": 20000,
        "use_masks": True,
        "threads": 1,
        "refine_icp": False,
        "icp_iterations": 30,
        "no_spn": False,
    }

    def weights_path(self) -> Path:
        """The checkpoint this run uses (``weights`` option, else the shipped one)."""
        return Path(self.options["weights"]) if self.options["weights"] else DEFAULT_WEIGHTS

    def describe(self) -> dict[str, Any]:
        """Name, seed, options and the checkpoint's sha256 (a new model is a new run)."""
        d = super().describe()
        p = self.weights_path()
        if p.is_file():
            d["options"]["weights_sha256"] = hashlib.sha256(p.read_bytes()).hexdigest()
        return d

    def setup(self, objects: Mapping[int, ObjectModel]) -> None:
        from u6d_bench.baselines.cor3d._torch import require_torch
        from u6d_bench.baselines.cor3d.cloud import object_cloud
        from u6d_bench.baselines.cor3d.inference import Cor3DPredictor, InferenceOptions
        from u6d_bench.baselines.cor3d.network import load_model

        torch = require_torch()
        o = self.options
        # one intra-op thread per process: OpenMP spinning on shared cores is far slower,
        # and u6d-predict --workers parallelises over frames instead
        torch.set_num_threads(int(o["threads"]))
        weights = self.weights_path()
        if o["device"].startswith("cuda") and not torch.cuda.is_available():
            raise U6DError(
                "device=cuda asked for, but torch sees no CUDA device",
                hint="use -O device=cpu (the default).",
            )
        torch.manual_seed(self.seed)
        net, self.meta = load_model(weights, device=o["device"])
        self.weights = weights
        inf_keys = InferenceOptions.__dataclass_fields__
        self.predictor = Cor3DPredictor(
            net, InferenceOptions(**{k: v for k, v in o.items() if k in inf_keys})
        )
        self.objects = {}
        for obj_id, obj in sorted(objects.items()):
            xyz, rgb = object_cloud(obj, int(o["object_points"]), seed=self.seed)
            self.objects[int(obj_id)] = self.predictor.embed_object(obj_id, xyz, rgb, obj.spec)

    def estimate(
        self,
        frame: Frame,
        rgb: np.ndarray | None,
        depth_m: np.ndarray,
        obj_ids: Sequence[int],
        masks: Mapping[int, np.ndarray] | None = None,
    ) -> list[Estimate]:
        rng = self.frame_rng(frame)
        scene = self.predictor.embed_scene(rgb, depth_m, np.asarray(frame.K, dtype=np.float64))
        out, segs = [], []
        for o in dict.fromkeys(int(i) for i in obj_ids):
            obj = self.objects.get(o)
            if obj is None:
                continue
            mask = masks.get(o) if (masks and self.options["use_masks"]) else None
            res = self.predictor.estimate(obj, scene, rng, mask)
            if res is not None:
                out.append(Estimate(frame.scene_id, frame.im_id, o, res.score, res.R, res.t))
                segs.append(Segment(o, float(res.score), self._segment_mask(scene, res)))
        self._segments = segs
        return out

    @staticmethod
    def _segment_mask(scene: Any, res: Any) -> np.ndarray:
        """The pixels of the SPN segment: (H, W) bool, every pixel whose point fell in a
        segmented voxel (``res.segment``, indices into ``scene.cloud``)."""
        mask = np.zeros(scene.shape, dtype=bool)
        if res.segment is not None and len(res.segment):
            on = np.zeros(len(scene.cloud), dtype=bool)
            on[res.segment] = True
            pix = scene.pixels[on[scene.cloud.inverse]]
            mask[pix[:, 1], pix[:, 0]] = True
        return mask
