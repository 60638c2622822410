"""Miniature dataset trees in exactly the real layouts (GraspNet, YCB-Video, BOP).

Built by the tests from the small meshes in tests/data/datasets/ (see ATTRIBUTION.md),
with random but plausible poses (objects 0.4-1.2 m in front of the camera). ``TREES``
names the trees the tests share; tests/conftest.py's ``dataset_tree`` fixture builds them.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
import scipy.io
import trimesh

from u6d_bench.geometry.mesh import diameter
from u6d_bench.geometry.transforms import random_rotations

DATA = Path(__file__).resolve().parents[1] / "data" / "datasets"
MESHES = DATA / "meshes"
LMO = DATA / "lmo"
YCB_MESHES = {
    "003_cracker_box": MESHES / "ycbv_003_cracker_box.obj",
    "005_tomato_soup_can": MESHES / "ycbv_005_tomato_soup_can.obj",
}
RS_K = np.array([[927.17, 0, 651.32], [0, 927.37, 349.62], [0, 0, 1.0]])


def random_poses(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    R = random_rotations(n, rng)
    t = np.column_stack(
        [rng.uniform(-0.15, 0.15, n), rng.uniform(-0.1, 0.1, n), rng.uniform(0.4, 1.2, n)]
    )
    return R, t


def _ply_bytes(mesh: trimesh.Trimesh) -> bytes:
    return trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=False)


def write_png(path: Path, array: np.ndarray) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)


# ---------------------------------------------------------------------- GraspNet
#: GraspNet's nominal intrinsics (graspnetAPI's get_camera_intrinsic); the tree's camK.npy
#: files differ from them, and from scene to scene, so a loader that ignored the files (or
#: read one scene's for all) would fail the tests.
GRASPNET_NOMINAL_K = {
    "realsense": RS_K,
    "kinect": np.array([[631.55, 0, 638.43], [0, 631.21, 366.50], [0, 0, 1.0]]),
}


def graspnet_camK(camera: str, scene: int) -> np.ndarray:
    """The test tree's camK.npy of one scene: the nominal K scaled and shifted a little."""
    K = GRASPNET_NOMINAL_K[camera].copy()
    k = scene % 7 + 1
    K[0, 0] *= 1 - 0.013 * k
    K[1, 1] *= 1 - 0.011 * k
    K[0, 2] += 2.5 * k
    K[1, 2] -= 1.5 * k
    return K


def _rigid(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _turn(axis, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    axis = np.asarray(axis, np.float64)
    return Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()


def make_graspnet(
    root: Path,
    scenes=(160, 161),
    n_frames: int = 3,
    objects=(0, 1),
    cameras=("realsense", "kinect"),
    seed: int = 0,
    xml: bool = True,
    images: bool = False,
) -> dict:
    """A GraspNet-1Billion tree; returns {(camera, scene, frame): [(obj_id, R, t)]}.

    Non-trivial where a loader could go wrong unnoticed: ``camK.npy`` is not the nominal
    K and differs by scene (:func:`graspnet_camK`; ``meta/*.mat`` holds the same K as
    ``intrinsic_matrix``); each scene is one static layout seen by a moving camera, as
    graspnetAPI describes it: ``camera_poses.npy[f]`` (frame f's camera in frame 0's,
    not identities) and ``cam0_wrt_table.npy`` (not the identity) put the camera-frame
    GT of every frame at the same table-frame pose; ``object_id_list.txt`` lists the
    objects in a scene-dependent order and each frame's ``cls_indexes`` in another, so
    ids mapped by position would fail. The truth is in ``cls_indexes`` order.
    """
    rng = np.random.default_rng(seed)
    meshes = list(YCB_MESHES.values())
    for k, oid in enumerate(objects):
        folder = root / "models" / f"{oid:03d}"
        folder.mkdir(parents=True, exist_ok=True)
        mesh = trimesh.load(meshes[k % len(meshes)], force="mesh", process=False)
        (folder / "nontextured.ply").write_bytes(_ply_bytes(mesh))  # metres
    truth = {}
    for s_index, s in enumerate(scenes):
        sdir = root / "scenes" / f"scene_{s:04d}"
        sdir.mkdir(parents=True, exist_ok=True)
        listed = list(objects)[::-1] if s_index % 2 == 0 else list(objects)
        (sdir / "object_id_list.txt").write_text("".join(f"{o}\n" for o in listed))
        for cam in cameras:
            cdir = sdir / cam
            (cdir / "meta").mkdir(parents=True, exist_ok=True)
            (cdir / "annotations").mkdir(parents=True, exist_ok=True)
            K = graspnet_camK(cam, s)
            np.save(cdir / "camK.npy", K)
            # the layout, seen from frame 0's camera: objects 0.4-1.2 m in front of it
            R0, t0 = random_poses(rng, len(objects))
            cam0_obj = [_rigid(R0[i], t0[i]) for i in range(len(objects))]
            # the camera circles the layout: frame f is turned by up to ~14 degrees about
            # a vertical axis through a point 0.8 m ahead of camera 0
            pivot = np.array([0.0, 0.0, 0.8])
            cam_poses = np.tile(np.eye(4), (256, 1, 1))
            for f in range(1, 256):
                turn = _turn([0.1, 1.0, 0.05 * (f % 3)], 0.05 * ((f - 1) % 5 + 1))
                cam_poses[f] = _rigid(turn, pivot - turn @ pivot)
            np.save(cdir / "camera_poses.npy", cam_poses)
            align = _rigid(_turn([1.0, 0.2, 0.0], 2.2), [0.05, -0.3, 0.62])
            np.save(cdir / "cam0_wrt_table.npy", align)
            for f in range(n_frames):
                order = np.roll(np.arange(len(objects)), f + 1)  # [1, 0], [0, 1], ...
                cam_obj = [np.linalg.inv(cam_poses[f]) @ cam0_obj[i] for i in order]
                R = np.stack([T[:3, :3] for T in cam_obj])
                t = np.stack([T[:3, 3] for T in cam_obj])
                ids = [objects[i] for i in order]
                poses = np.concatenate([R, t[:, :, None]], axis=2).transpose(1, 2, 0)
                scipy.io.savemat(
                    cdir / "meta" / f"{f:04d}.mat",
                    {
                        "poses": poses.astype(np.float32),
                        "cls_indexes": np.array([[o + 1 for o in ids]], dtype=np.uint8),
                        "intrinsic_matrix": K,
                        "factor_depth": np.array([[1000]], dtype=np.uint16),
                    },
                )
                R32 = poses.astype(np.float32).astype(np.float64)
                truth[(cam, s, f)] = [(o, R32[:, :3, i], R32[:, 3, i]) for i, o in enumerate(ids)]
                if xml:
                    write_graspnet_xml(
                        cdir / "annotations" / f"{f:04d}.xml",
                        [(o, R[i], t[i]) for i, o in enumerate(ids)],
                    )
                if images and f == 0:
                    write_png(cdir / "rgb" / f"{f:04d}.png", np.full((720, 1280, 3), 90, np.uint8))
                    depth = np.full((720, 1280), 800, np.uint16)
                    depth[:10] = 0
                    write_png(cdir / "depth" / f"{f:04d}.png", depth)
                    label = np.zeros((720, 1280), np.uint8)
                    label[100:200, 100:300] = objects[0] + 1
                    write_png(cdir / "label" / f"{f:04d}.png", label)
    return truth


def _quat(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def write_graspnet_xml(path: Path, instances) -> None:
    """The annotation XML as GraspNet writes it (poses rounded to 4 decimals)."""
    lines = ['<?xml version="1.0" ?>', "<scene>"]
    for oid, R, t in instances:
        q = _quat(R)
        lines += [
            "  <obj>",
            f"    <obj_id>{oid}</obj_id>",
            f"    <obj_name>{oid:03d}.ply</obj_name>",
            f"    <obj_path>/graspnet/models/{oid:03d}.ply</obj_path>",
            "    <pos_in_world>" + " ".join(f"{v:.4f}" for v in t) + "</pos_in_world>",
            "    <ori_in_world>" + " ".join(f"{v:.4f}" for v in q) + "</ori_in_world>",
            "  </obj>",
        ]
    lines.append("</scene>")
    path.write_text("\n".join(lines) + "\n")


# ---------------------------------------------------------------------- YCB-Video
def make_ycbv(root: Path, frames=((48, 1), (48, 2), (59, 7)), extra=((60, 1),), seed=1) -> dict:
    """A YCB-Video tree: keyframe.txt lists ``frames``; train.txt lists ``extra`` too."""
    from u6d_bench.datasets.bop import NAMES

    rng = np.random.default_rng(seed)
    names = [NAMES["ycbv"][i] for i in range(1, 22)]
    (root / "image_sets").mkdir(parents=True, exist_ok=True)
    (root / "image_sets" / "classes.txt").write_text("\n".join(names) + "\n")
    (root / "image_sets" / "keyframe.txt").write_text(
        "".join(f"{v:04d}/{f:06d}\n" for v, f in frames)
    )
    (root / "image_sets" / "train.txt").write_text(
        "".join(f"{v:04d}/{f:06d}\n" for v, f in (*frames, *extra))
    )
    # class 2 = 003_cracker_box, 4 = 005_tomato_soup_can
    for name in YCB_MESHES:
        d = root / "models" / name
        d.mkdir(parents=True, exist_ok=True)
        shutil.copy(YCB_MESHES[name], d / "textured_simple.obj")
    cls = [2, 4]
    truth = {}
    for v, f in (*frames, *extra):
        d = root / "data" / f"{v:04d}"
        d.mkdir(parents=True, exist_ok=True)
        R, t = random_poses(rng, len(cls))
        poses = np.concatenate([R, t[:, :, None]], axis=2).transpose(1, 2, 0)
        scipy.io.savemat(
            d / f"{f:06d}-meta.mat",
            {
                "poses": poses,
                "cls_indexes": np.array(cls, dtype=np.float64).reshape(-1, 1),
                "factor_depth": np.array([[10000]]),
                "intrinsic_matrix": np.eye(3),
                "center": np.zeros((len(cls), 2)),
            },
        )
        truth[(v, f)] = [(c, R[i], t[i]) for i, c in enumerate(cls)]
    return truth


# ---------------------------------------------------------------------- BOP
#: LM-O's eggbox and glue symmetries (benchmark-facts section 4), mm
EGGBOX = [
    -0.999964,
    -0.00333777,
    -0.0077452,
    0.232611,
    0.00321462,
    -0.999869,
    0.0158593,
    0.694388,
    -0.00779712,
    0.0158338,
    0.999844,
    -0.0792063,
    0,
    0,
    0,
    1,
]
GLUE = [
    -0.999633,
    0.026679,
    0.00479336,
    -0.262139,
    -0.0266744,
    -0.999644,
    0.00100504,
    -0.197966,
    0.00481847,
    0.000876815,
    0.999988,
    0.0321652,
    0,
    0,
    0,
    1,
]


def make_bop(
    root: Path,
    scenes=(1, 2),
    n_images: int = 3,
    seed: int = 2,
    scene_camera: bool = True,
    gt_info: bool = True,
    targets: bool = False,
    images: bool = False,
) -> dict:
    """A BOP tree with 3 objects (1: can, continuous + flip; 2: box, finite; 3: none)."""
    rng = np.random.default_rng(seed)
    models = root / "models"
    models.mkdir(parents=True, exist_ok=True)
    can = trimesh.creation.cylinder(radius=30.0, height=100.0, sections=32)
    box = trimesh.creation.box((40.0, 60.0, 80.0))
    ape = trimesh.load(LMO / "models" / "obj_000001.ply", force="mesh", process=False)
    info = {}
    for oid, mesh in ((1, can), (2, box), (3, ape)):
        (models / f"obj_{oid:06d}.ply").write_bytes(_ply_bytes(mesh))
        lo, ext = mesh.bounds[0], mesh.extents
        info[str(oid)] = {
            "diameter": diameter(mesh.vertices),
            "min_x": lo[0],
            "min_y": lo[1],
            "min_z": lo[2],
            "size_x": ext[0],
            "size_y": ext[1],
            "size_z": ext[2],
        }
    info["1"]["symmetries_continuous"] = [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]
    info["1"]["symmetries_discrete"] = [[1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]]
    info["2"]["symmetries_discrete"] = [
        [-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
        [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1],
        [-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1],
    ]
    (models / "models_info.json").write_text(json.dumps(info, indent=2))
    (root / "camera.json").write_text(
        json.dumps(
            {
                "cx": 325.26,
                "cy": 242.05,
                "depth_scale": 1.0,
                "fx": 572.41,
                "fy": 573.57,
                "height": 480,
                "width": 640,
            }
        )
    )
    truth = {}
    tlist = []
    for s in scenes:
        sdir = root / "test" / f"{s:06d}"
        sdir.mkdir(parents=True, exist_ok=True)
        gt, cam, ginfo = {}, {}, {}
        for im in range(n_images):
            ids = [1, 2, 3] if im % 2 == 0 else [3, 1]
            R, t = random_poses(rng, len(ids))
            gt[str(im)] = [
                {
                    "cam_R_m2c": R[i].reshape(-1).tolist(),
                    "cam_t_m2c": (t[i] * 1000).tolist(),
                    "obj_id": o,
                }
                for i, o in enumerate(ids)
            ]
            K = [572.41 + s, 0, 325.26, 0, 573.57 + s, 242.05, 0, 0, 1]
            cam[str(im)] = {"cam_K": K, "depth_scale": 0.1}
            vf = rng.uniform(0.1, 1.0, len(ids))
            ginfo[str(im)] = [{"visib_fract": float(v), "px_count_visib": 100} for v in vf]
            truth[(s, im)] = [(o, R[i], t[i], vf[i]) for i, o in enumerate(ids)]
            if im != 1:  # image 1 is not a BOP19 target; only object 3 of image 0 counts
                for o in sorted(set(ids)) if im != 0 else [3]:
                    tlist.append({"im_id": im, "inst_count": 1, "obj_id": o, "scene_id": s})
            if images and im == 0:
                write_png(sdir / "rgb" / f"{im:06d}.png", np.full((480, 640, 3), 7, np.uint8))
                write_png(sdir / "depth" / f"{im:06d}.png", np.full((480, 640), 9000, np.uint16))
                m = np.zeros((480, 640), np.uint8)
                m[10:20, 30:50] = 255
                write_png(sdir / "mask_visib" / f"{im:06d}_{1:06d}.png", m)
        (sdir / "scene_gt.json").write_text(json.dumps(gt))
        if scene_camera:
            (sdir / "scene_camera.json").write_text(json.dumps(cam))
        if gt_info:
            (sdir / "scene_gt_info.json").write_text(json.dumps(ginfo))
    if targets:
        (root / "test_targets_bop19.json").write_text(json.dumps(tlist))
    return truth


def copy_lmo(root: Path) -> Path:
    """The real LM-O tree (scene 000002's files, decimated models) under ``root``/lmo."""
    dst = root / "lmo"
    shutil.copytree(LMO, dst)
    return dst


# ---------------------------------------------------------------------- recipes
def _synthetic(**kw):
    """A ``make_synthetic(root, preset="tiny", **kw)`` recipe (no truth: the tree holds it)."""

    def make(root: Path) -> None:
        from u6d_bench.datasets.synth import make_synthetic

        make_synthetic(root, preset="tiny", **kw)

    return make


class TreeRecipe(NamedTuple):
    """How tests/conftest.py's ``dataset_tree`` fixture builds one named tree.

    A NamedTuple, not a dataclass: tests/baselines/test_predict.py loads this file by path,
    without a ``sys.modules`` entry, which dataclasses need.

    Attributes
    ----------
    kind : str
        The ``open_dataset`` kind that reads the tree.
    make : callable
        ``make(root)`` writes the tree under ``root``; returns its truth (or None).
    leaf : str or None
        The tree's folder name inside its temporary folder (dataset names derive from
        it); None: the temporary folder itself.
    copy_as : str
        The folder name of ``dataset_copy``'s per-test copy under ``tmp_path``.
    bundle : dict
        ``build_bundle`` keyword arguments of ``dataset_bundle``; ``name`` is the bundle's
        file name, written next to the tree.
    """

    kind: str
    make: Callable[[Path], object]
    leaf: str | None = None
    copy_as: str = "copy"
    bundle: Mapping = MappingProxyType({"name": "b.u6d"})


#: The miniature trees of the tests, by name (each test module picks one with DATASET_TREE).
TREES: dict[str, TreeRecipe] = {
    # the loaders' own trees (tests/datasets/test_{bop,ycbv,graspnet}.py)
    "bop": TreeRecipe("bop", lambda root: make_bop(root, targets=True), "toyds", "toyds"),
    "ycbv": TreeRecipe("ycbv", make_ycbv, "YCB_Video_Dataset", "Y"),
    "graspnet": TreeRecipe(
        "graspnet",
        lambda root: make_graspnet(root, scenes=(160, 161), n_frames=3, objects=(0, 1)),
        copy_as="g",
    ),
    # GraspNet with images: the image readers and the `u6d-bench build/info/verify` commands
    "graspnet-images": TreeRecipe(
        "graspnet",
        lambda root: make_graspnet(
            root, scenes=(160,), n_frames=2, cameras=("realsense",), images=True
        ),
    ),
    # synthetic scenes: noise-free (galleries, overlays; VSD) and noisy depth (depth store)
    "synth-clean": TreeRecipe(
        "synthetic", _synthetic(seed=5, scenes=1, frames=2, noise=False), "tree"
    ),
    "synth-vsd": TreeRecipe(
        "synthetic",
        _synthetic(seed=2, scenes=1, frames=2, noise=False),
        "syn",
        bundle={"name": "b.u6d", "n_points": 100},
    ),
    "synth-depth": TreeRecipe(
        "synthetic",
        _synthetic(seed=5, scenes=1, frames=2),
        "syn",
        bundle={"name": "d.u6d", "n_points": 100},
    ),
}
