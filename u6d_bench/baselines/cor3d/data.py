"""Training samples for 3DCor: frames in memory, augmentation, voxelisation and targets.

A training sample is one (scene, object) pair of one frame: the scene cloud cropped around
the object (so a CPU step stays small; the backbone is local, so the crop changes little),
the object's model cloud, the per-voxel segmentation label and the positive/negative pairs
of :mod:`.pairs`. Augmentation as in the paper: the scene is rotated about the camera's z
axis, the object about a random axis; colours are jittered. Labels are computed before the
rotations are applied (voxel centroids are mapped back), so they stay exact.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from u6d_bench.baselines.cor3d.cloud import VoxelCloud, voxelize
from u6d_bench.baselines.cor3d.pairs import (
    object_labels,
    sample_pairs,
    symmetry_elements,
    to_model_frame,
)
from u6d_bench.geometry.transforms import rotation_about_axis
from u6d_bench.symmetry.spec import SymmetrySpec


@dataclass(frozen=True, eq=False)
class TrainObject:
    """An object's dense model cloud (model frame, metres), colours and symmetries."""

    obj_id: int
    xyz: np.ndarray
    rgb: np.ndarray | None
    spec: SymmetrySpec = field(default_factory=SymmetrySpec.none)

    @property
    def elements(self):
        """Finite stand-in for the symmetry set (cached on first use)."""
        cached = self.__dict__.get("_elements")
        if cached is None:
            cached = symmetry_elements(self.spec)
            object.__setattr__(self, "_elements", cached)
        return cached


@dataclass(frozen=True, eq=False)
class TrainFrame:
    """One training image as a camera-frame cloud with its ground truth.

    Attributes
    ----------
    xyz : (N, 3) float32, metres (camera frame)
    rgb : (N, 3) float32 in [0, 1], or None
    instance : (N,) int16 or None
        Index into ``instances`` of the object each point shows (-1 none), from the
        dataset's masks; None: labels come from the distance to the posed model.
    instances : list of (obj_id, R (3,3), t (3,) metres)
    name : str
        Where it came from (for messages).
    """

    xyz: np.ndarray
    rgb: np.ndarray | None
    instance: np.ndarray | None
    instances: list
    name: str = ""


@dataclass(frozen=True, eq=False)
class Sample:
    """Everything one loss term needs, as numpy arrays (see :func:`make_sample`)."""

    scene: VoxelCloud
    obj: VoxelCloud
    seg: np.ndarray  # (Vs,) float32 0/1
    obj_idx: np.ndarray  # (P,) int64
    scene_idx: np.ndarray  # (P,) int64
    pair_label: np.ndarray  # (P,) float32
    obj_id: int
    #: (Vs,) float32 0/1: the voxel shows another object of the frame (None: no masks)
    other: np.ndarray | None = None


@dataclass(frozen=True)
class SampleOptions:
    """How samples are drawn (all lengths in metres)."""

    voxel_m: float = 0.005
    crop_m: float = 0.20
    k1: int = 100
    k2: int = 600
    pos_m: float = 0.01
    neg_m: float = 0.10
    #: distance to the posed model that labels a scene point as the object (no masks)
    label_tol_m: float = 0.006
    #: a sample is drawn for an instance only if this many scene voxels show it
    min_visible: int = 20
    augment: bool = True
    colour_jitter: float = 0.1
    #: the crop's centre is shifted from the object's origin by up to this much per axis
    #: (so that the target is not always at the centre of the cloud)
    crop_shift_m: float = 0.05


def _rot_z(angle: float) -> np.ndarray:
    return rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.array(angle))


def _random_axis_rotation(rng: np.random.Generator) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return rotation_about_axis(axis, np.array(rng.uniform(0, 2 * np.pi)))


def _jitter(rgb, rng, amount):
    if rgb is None or amount <= 0:
        return rgb
    gain = 1.0 + rng.uniform(-amount, amount, size=3)
    return np.clip(rgb * gain + rng.uniform(-amount, amount) * 0.5, 0.0, 1.0)


def make_sample(
    frame: TrainFrame,
    k: int,
    objects: Mapping[int, TrainObject],
    options: SampleOptions,
    rng: np.random.Generator,
) -> Sample | None:
    """The training sample of instance ``k`` of ``frame``; None if it is barely visible."""
    obj_id, R, t = frame.instances[k]
    obj = objects[obj_id]
    o = options
    # crop: a ball around the object's origin, shifted a little so it is not always centred
    centre = t + (rng.uniform(-o.crop_shift_m, o.crop_shift_m, 3) if o.augment else 0.0)
    keep = np.einsum("ni,ni->n", frame.xyz - centre, frame.xyz - centre) < o.crop_m**2
    xyz = frame.xyz[keep].astype(np.float64)
    rgb = None if frame.rgb is None else frame.rgb[keep].astype(np.float64)

    Rz = _rot_z(rng.uniform(0, 2 * np.pi)) if o.augment else np.eye(3)
    Ra = _random_axis_rotation(rng) if o.augment else np.eye(3)
    scene = voxelize(
        xyz @ Rz.T, o.voxel_m, _jitter(rgb, rng, o.colour_jitter) if o.augment else rgb
    )
    cloud = voxelize(
        obj.xyz @ Ra.T, o.voxel_m, _jitter(obj.rgb, rng, o.colour_jitter) if o.augment else obj.rgb
    )

    scene_model = to_model_frame(scene.xyz @ Rz, R, t)  # undo Rz, then the GT pose
    obj_model = cloud.xyz @ Ra  # undo Ra
    if frame.instance is not None:
        mine = (frame.instance[keep] == k).astype(np.float64)
        seg = np.bincount(scene.inverse, mine, len(scene)) / np.bincount(
            scene.inverse, minlength=len(scene)
        )
        seg = seg > 0.5
        theirs = ((frame.instance[keep] >= 0) & (frame.instance[keep] != k)).astype(np.float64)
        other = (np.bincount(scene.inverse, theirs, len(scene)) / np.bincount(
            scene.inverse, minlength=len(scene)
        ) > 0.5).astype(np.float32)
    else:
        seg = object_labels(scene_model, obj.xyz, o.label_tol_m)
        other = None
    if seg.sum() < o.min_visible:
        return None
    tree = cKDTree(obj_model)
    oi, si, lab = sample_pairs(
        obj_model,
        scene_model,
        seg,
        obj.elements,
        rng,
        k1=o.k1,
        k2=o.k2,
        pos_m=o.pos_m,
        neg_m=o.neg_m,
        tree=tree,
    )
    return Sample(scene, cloud, seg.astype(np.float32), oi, si, lab, int(obj_id), other)


def draw_samples(
    frames: list[TrainFrame],
    objects: Mapping[int, TrainObject],
    n: int,
    options: SampleOptions,
    rng: np.random.Generator,
    max_tries: int = 50,
) -> list[Sample]:
    """``n`` samples of random (frame, visible instance) pairs."""
    out: list[Sample] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > max_tries * n:
            from u6d_bench.errors import U6DError

            raise U6DError(
                f"could not draw {n} training samples in {tries} tries: objects are barely "
                "visible in the training frames",
                hint="check the training data (depth, poses) or lower min_visible.",
            )
        f = frames[int(rng.integers(len(frames)))]
        if not f.instances:
            continue
        k = int(rng.integers(len(f.instances)))
        if f.instances[k][0] not in objects:
            continue
        s = make_sample(f, k, objects, options, rng)
        if s is not None:
            out.append(s)
    return out


# ---------------------------------------------------------------------- reading datasets
def _open_training_dataset(root):
    """A loader for a training folder: a GraspNet root (its train split) or a BOP tree."""
    from pathlib import Path

    from u6d_bench.datasets.base import open_dataset

    root = Path(root)
    if (root / "scenes").is_dir() and (root / "models").is_dir():
        return open_dataset("graspnet", root, split="train")
    return open_dataset("synthetic", root)


def load_training_data(
    roots,
    *,
    voxel_m: float = 0.005,
    object_points: int = 20000,
    max_depth_m: float = 2.0,
    max_frames: int | None = None,
    progress=None,
) -> tuple[list[TrainFrame], dict[int, TrainObject]]:
    """Frames and objects of BOP-layout trees (``u6d-bench synth``) or GraspNet's train split.

    Each frame is back-projected (with colours and, where the layout has them, the visible
    instance masks) and thinned to a grid of ``voxel_m / 2`` so that later voxelisation at
    ``voxel_m`` after augmentation still sees every voxel. Objects are sampled from their
    meshes (``object_points`` surface points with colour).

    Raises
    ------
    U6DError
        A folder that is no dataset, an object id shared by two folders with different
        models, or no frames at all.
    """
    from u6d_bench.baselines.cor3d.cloud import colours_at, object_cloud
    from u6d_bench.baselines.scene import backproject
    from u6d_bench.datasets.build import resolve_specs
    from u6d_bench.datasets.images import read_depth_m, read_mask, read_rgb
    from u6d_bench.errors import U6DError

    frames: list[TrainFrame] = []
    objects: dict[int, TrainObject] = {}
    for root in roots:
        ds = _open_training_dataset(root)
        models = ds.objects()
        # the same spec resolution as bundles (symmetry_specs/, then models_info.json)
        specs, _ = resolve_specs(ds, sorted(models), assume_asymmetric=True)
        for obj_id, obj in sorted(models.items()):
            if obj_id in objects:
                continue
            xyz, rgb = object_cloud(obj, object_points, seed=int(obj_id))
            objects[int(obj_id)] = TrainObject(int(obj_id), xyz, rgb, specs[obj_id])
        for frame in ds.frames():
            if max_frames is not None and len(frames) >= max_frames:
                break
            gts = ds.gt(frame)
            depth = read_depth_m(frame)
            rgb_img = read_rgb(frame) if frame.rgb_path is not None else None
            pts, pix = backproject(depth, frame.K, max_depth_m=max_depth_m)
            inst = None
            if frame.mask_path is not None:
                try:
                    lab = np.full(depth.shape, -1, np.int16)
                    for k in range(len(gts)):
                        lab[read_mask(frame, gts[k].obj_id, instance=k)] = k
                    inst = lab[pix[:, 1], pix[:, 0]]
                except U6DError:
                    inst = None  # no usable masks: labels from the posed models
            col = colours_at(rgb_img, pix)
            fine = voxelize(pts, voxel_m / 2)
            first = np.zeros(len(fine), np.int64)
            first[fine.inverse[::-1]] = np.arange(len(pts))[::-1]  # a point of each voxel
            frames.append(TrainFrame(
                fine.xyz.astype(np.float32),
                None if col is None else col[first].astype(np.float32),
                None if inst is None else inst[first],
                [(int(g.obj_id), np.asarray(g.R), np.asarray(g.t_m)) for g in gts],
                f"{root}:{frame.scene_id}/{frame.im_id}",
            ))
            if progress is not None:
                progress(len(frames))
    if not frames:
        raise U6DError("no training frames found in " + ", ".join(str(r) for r in roots),
                       hint="make some with `u6d-bench synth --objects train -o DIR`.")
    return frames, objects
