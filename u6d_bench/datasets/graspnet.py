"""GraspNet-1Billion (the real part of the benchmark), read with scipy.io and xml.etree only.

Layout (as distributed)::

    ROOT/models/XXX/nontextured.ply           metres (textured.obj also accepted)
    ROOT/scenes/scene_XXXX/object_id_list.txt 0-based object ids of the scene
    ROOT/scenes/scene_XXXX/<camera>/camK.npy  3x3 intrinsics (authoritative)
    ROOT/scenes/scene_XXXX/<camera>/{rgb,depth,label}/XXXX.png
    ROOT/scenes/scene_XXXX/<camera>/meta/XXXX.mat        poses (3,4,N) m, cls_indexes 1-based
    ROOT/scenes/scene_XXXX/<camera>/annotations/XXXX.xml  rounded poses, cross-check only

Ids (the benchmark's decision): scene_id = scene number, im_id = frame number 0-255,
obj_id = GraspNet's 0-based object id (``cls_indexes - 1``). One split per camera.

Intrinsics: ``camK.npy``, as graspnetAPI reads it for point clouds. Each frame's
``meta/XXXX.mat`` holds an ``intrinsic_matrix`` too; where it differs from ``camK.npy`` by
more than :data:`K_TOL_PX` the loader warns (once per scene, with both matrices' focal
lengths and centres and the number of frames) and still uses ``camK.npy``.
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from u6d_bench.datasets._io import read_lines, read_npy, read_pose_meta_k, require_dir
from u6d_bench.datasets.base import Dataset, _ranges
from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.geometry.transforms import quaternion_to_matrix
from u6d_bench.records import Frame, GTInstance, ObjectModel

#: split -> scene range (benchmark-facts section 2)
SPLITS: dict[str, range] = {
    "train": range(0, 100),
    "seen": range(100, 130),
    "similar": range(130, 160),
    "novel": range(160, 190),
    "test": range(100, 190),
    "all": range(0, 190),  # graspnetAPI's GraspNet(split="all")
}
ALIASES = {"test_seen": "seen", "test_similar": "similar", "test_novel": "novel"}
#: camera -> (fx, fy, cx, cy), 1280x720: used only where a scene lacks camK.npy
CAMERAS: dict[str, tuple[float, float, float, float]] = {
    "realsense": (927.17, 927.37, 651.32, 349.62),
    "kinect": (631.55, 631.21, 638.43, 366.50),
}
WIDTH, HEIGHT = 1280, 720
DEPTH_SCALE_MM = 1.0  # depth png in mm (factor_depth 1000)
#: the XML's poses are rounded to 4 decimals: disagreements beyond these are reported
XML_TOL_M = 2e-3
XML_TOL_DEG = 1.0
MAX_WARNINGS = 20
#: camK.npy and a meta file's intrinsic_matrix agree when no entry differs by more (px)
K_TOL_PX = 0.01
_FRAME_RE = re.compile(r"^(\d{4})\.mat$")


def _k_matrix(fx, fy, cx, cy) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


class GraspNetDataset(Dataset):
    """GraspNet-1Billion test or train split for one camera.

    Parameters
    ----------
    root : path
        The folder holding ``scenes/`` and ``models/``.
    split : {"novel", "similar", "seen", "train", "test", "all"}
        Default ``novel`` (``test_novel`` etc. are accepted); ``all`` is scenes 0-189,
        as graspnetAPI's ``split="all"``.
    camera : {"realsense", "kinect"}
        Default ``realsense``.
    check_annotations : bool
        Cross-check each frame's ``annotations/XXXX.xml`` (when present) against its
        ``meta/XXXX.mat`` and report disagreements (U6DWarning; counted in
        :attr:`disagreements`). The ``.mat`` poses are used either way.
    """

    kind = "graspnet"

    def __init__(
        self, root, split=None, camera=None, *, check_annotations: bool = True, **kw
    ) -> None:
        super().__init__(root, split, camera, **kw)
        split = ALIASES.get(split or "novel", split or "novel")
        if split not in SPLITS:
            raise U6DError(
                f"unknown GraspNet split {self.split!r}",
                hint=f"use one of {', '.join(SPLITS)}.",
            )
        camera = camera or "realsense"
        if camera not in CAMERAS:
            raise U6DError(f"unknown GraspNet camera {camera!r}", hint="use realsense or kinect.")
        self.split, self.camera = split, camera
        self.check_annotations = check_annotations
        #: (xml path, obj_id or None, message) for every cross-check disagreement found
        self.disagreements: list[tuple[Path, int | None, str]] = []
        #: scene -> frames whose meta intrinsic_matrix differs from camK.npy
        self.intrinsics_disagreements: dict[int, list[int]] = {}
        scenes_dir = require_dir(
            self.root / "scenes",
            "GraspNet scenes folder",
            hint="give the GraspNet-1Billion root (the folder holding scenes/ and models/).",
        )
        wanted = list(SPLITS[split])
        chosen = self._select_scenes(wanted, f"GraspNet split {split!r}")
        missing = [s for s in chosen if not (scenes_dir / f"scene_{s:04d}").is_dir()]
        if missing:
            raise U6DError(
                f"{len(missing)} scene folder(s) of split {split!r} are missing: "
                f"scene_{{{_ranges(missing)}}}",
                path=scenes_dir,
                hint="extract the missing scenes, or build a subset with --scenes "
                f"(e.g. --scenes {chosen[0]}-{chosen[0] + 1}).",
            )
        self._scenes = chosen
        self._scene_objects: dict[int, list[int]] = {}

    @property
    def name(self) -> str:
        return self.split if self.camera == "realsense" else f"{self.split}-{self.camera}"

    def provenance(self) -> dict:
        return {
            "model_frame": "graspnet (models/XXX/nontextured.ply, metres)",
            "pose_source": "meta/XXXX.mat (annotations/*.xml cross-checked)"
            if self.check_annotations
            else "meta/XXXX.mat",
            "scenes": _ranges(self._scenes),
            "annotation_disagreements": len(self.disagreements),
        }

    # ------------------------------------------------------------------ paths
    def scene_dir(self, scene_id: int) -> Path:
        return self.root / "scenes" / f"scene_{scene_id:04d}"

    def camera_dir(self, scene_id: int) -> Path:
        return self.scene_dir(scene_id) / self.camera

    def meta_path(self, frame: Frame) -> Path:
        return self.camera_dir(frame.scene_id) / "meta" / f"{frame.im_id:04d}.mat"

    def xml_path(self, frame: Frame) -> Path:
        return self.camera_dir(frame.scene_id) / "annotations" / f"{frame.im_id:04d}.xml"

    # ------------------------------------------------------------------ objects
    def scene_object_ids(self, scene_id: int) -> list[int]:
        """The 0-based ids in ``object_id_list.txt`` of one scene."""
        if scene_id not in self._scene_objects:
            path = self.scene_dir(scene_id) / "object_id_list.txt"
            ids = []
            for line, text in read_lines(path, "object_id_list.txt"):
                try:
                    ids.append(int(text))
                except ValueError:
                    raise U6DError(
                        f"expected an object id, got {text!r}", path=path, line=line
                    ) from None
            self._scene_objects[scene_id] = ids
        return self._scene_objects[scene_id]

    def _all_objects(self) -> dict[int, ObjectModel]:
        ids = sorted({i for s in self._scenes for i in self.scene_object_ids(s)})
        models = self.root / "models"
        out = {}
        for oid in ids:
            folder = models / f"{oid:03d}"
            mesh = next(
                (folder / n for n in ("nontextured.ply", "textured.obj") if (folder / n).is_file()),
                None,
            )
            if mesh is None:
                raise U6DError(
                    "object has no model (expected nontextured.ply or textured.obj)",
                    path=folder,
                    obj=oid,
                    hint="extract models.zip of GraspNet-1Billion into the dataset root.",
                )
            out[oid] = ObjectModel(obj_id=oid, name=f"{oid:03d}", mesh_path=mesh, units="m")
        return out

    # ------------------------------------------------------------------ frames
    def _scene_K(self, scene_id: int) -> np.ndarray:
        path = self.camera_dir(scene_id) / "camK.npy"
        if path.is_file():
            return read_npy(path, (3, 3), "camK.npy")
        warnings.warn(
            f"{path}: missing; using GraspNet's nominal {self.camera} intrinsics",
            U6DWarning,
            stacklevel=3,
        )
        return _k_matrix(*CAMERAS[self.camera])

    def frames(self) -> Iterator[Frame]:
        for s in self._scenes:
            cam = require_dir(
                self.camera_dir(s),
                f"{self.camera} folder of scene {s}",
                hint="extract this scene's camera data, or choose the other --camera.",
            )
            meta = require_dir(cam / "meta", f"meta folder of scene {s}")
            ims = sorted(int(m.group(1)) for p in meta.iterdir() if (m := _FRAME_RE.match(p.name)))
            if not ims:
                raise U6DError("no XXXX.mat files", path=meta, hint="extract this scene again.")
            K = self._scene_K(s)
            for im in ims:
                yield Frame(
                    scene_id=s,
                    im_id=im,
                    K=K,
                    width=WIDTH,
                    height=HEIGHT,
                    rgb_path=cam / "rgb" / f"{im:04d}.png",
                    depth_path=cam / "depth" / f"{im:04d}.png",
                    mask_path=cam / "label" / f"{im:04d}.png",
                    depth_scale_mm=DEPTH_SCALE_MM,
                    camera=self.camera,
                )

    # ------------------------------------------------------------------ GT
    def _gt(self, frame: Frame) -> list[GTInstance]:
        path = self.meta_path(frame)
        poses, cls, K_meta = read_pose_meta_k(
            path, factor_depth=1000.0, dataset="GraspNet", depth_unit="mm", redo="scene"
        )
        if K_meta is not None and np.abs(K_meta - frame.K).max() > K_TOL_PX:
            self._intrinsics_disagree(frame, path, K_meta)
        try:
            obj_ids = [int(round(float(c))) - 1 for c in cls]
        except (TypeError, ValueError):
            raise U6DError("'cls_indexes' must be integers", path=path) from None
        known = set(self.scene_object_ids(frame.scene_id))
        for oid in obj_ids:
            if oid not in known:
                raise U6DError(
                    f"GT lists object {oid} (cls_indexes {oid + 1}), which the scene's "
                    "object_id_list.txt does not",
                    path=path,
                    obj=oid,
                    hint="the scene's files disagree; re-extract the scene.",
                )
        R = self._rotations(
            poses[:, :3, :].transpose(2, 0, 1), path=path, obj_ids=obj_ids, what="pose rotation"
        )
        t = np.ascontiguousarray(poses[:, 3, :].T)
        if not np.isfinite(t).all():
            k = int(np.flatnonzero(~np.isfinite(t).all(axis=1))[0])
            raise U6DError("pose translation is not finite", path=path, obj=obj_ids[k])
        out = [
            GTInstance(frame.scene_id, frame.im_id, oid, R[k], t[k])
            for k, oid in enumerate(obj_ids)
        ]
        if self.check_annotations:
            self._cross_check(self.xml_path(frame), out)
        return out

    def _cross_check(self, path: Path, inst: list[GTInstance]) -> None:
        """Compare the XML's rounded poses with the .mat ones; warn on disagreement."""
        if not path.is_file():
            return
        try:
            root = ET.parse(path).getroot()
        except (ET.ParseError, OSError) as e:
            self._disagree(path, None, f"annotation XML cannot be parsed ({e})")
            return
        xml = {}
        for obj in root.iter("obj"):
            try:
                oid = int(obj.findtext("obj_id"))
                pos = np.array(obj.findtext("pos_in_world").split(), dtype=np.float64)
                quat = np.array(obj.findtext("ori_in_world").split(), dtype=np.float64)
                if pos.shape != (3,) or quat.shape != (4,):
                    raise ValueError
            except (TypeError, ValueError, AttributeError):
                self._disagree(path, None, "annotation XML has an unreadable <obj> entry")
                continue
            xml[oid] = (quaternion_to_matrix(quat), pos)
        mat = {g.obj_id: g for g in inst}
        if set(xml) != set(mat):
            self._disagree(
                path,
                None,
                f"objects differ: meta .mat has {sorted(mat)}, XML has {sorted(xml)}",
            )
        for oid in sorted(set(xml) & set(mat)):
            Rx, tx = xml[oid]
            g = mat[oid]
            dt = float(np.linalg.norm(tx - g.t_m))
            cos = np.clip((np.trace(Rx.T @ g.R) - 1) / 2, -1.0, 1.0)
            da = float(np.degrees(np.arccos(cos)))
            if dt > XML_TOL_M or da > XML_TOL_DEG:
                self._disagree(
                    path,
                    oid,
                    f"XML pose differs from meta .mat by {dt * 1000:.1f} mm / {da:.2f} deg "
                    "(using the .mat)",
                )

    def _intrinsics_disagree(self, frame: Frame, path: Path, K_meta: np.ndarray) -> None:
        """Warn (once per scene, the first frame named) that camK.npy and the meta differ."""
        frames = self.intrinsics_disagreements.setdefault(frame.scene_id, [])
        frames.append(frame.im_id)
        if len(frames) > 1:
            return

        def fc(K):
            return (f"fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f}")

        warnings.warn(
            f"{path}: intrinsic_matrix ({fc(K_meta)}) differs from "
            f"{self.camera_dir(frame.scene_id) / 'camK.npy'} ({fc(frame.K)}) by up to "
            f"{np.abs(K_meta - frame.K).max():.2f} px; using camK.npy, as graspnetAPI does "
            "(later frames of this scene are counted in intrinsics_disagreements, not "
            "repeated); check that camK.npy belongs to this scene and camera",
            U6DWarning,
            stacklevel=4,
        )

    def _disagree(self, path: Path, oid: int | None, msg: str) -> None:
        self.disagreements.append((path, oid, msg))
        if len(self.disagreements) > MAX_WARNINGS:
            return  # counted in provenance(); the first ones say what kind they are
        where = f"{path}" + (f" (object {oid})" if oid is not None else "")
        warnings.warn(f"{where}: {msg}", U6DWarning, stacklevel=4)
