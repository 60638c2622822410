"""Any BOP dataset (lmo, ycbv, tless, ..., and the trees ``u6d-bench synth`` writes).

Layout (https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md)::

    ROOT/models/obj_XXXXXX.ply             mm
    ROOT/models/models_info.json           diameter, extents, symmetries (mm)
    ROOT/camera.json | camera_<cam>.json   fx fy cx cy width height depth_scale
    ROOT/test_targets_bop19.json           optional: the images/objects BOP evaluates
    ROOT/<split>/XXXXXX/scene_gt.json      per image: obj_id, cam_R_m2c (9), cam_t_m2c (mm)
    ROOT/<split>/XXXXXX/scene_camera.json  per image: cam_K (9), depth_scale (optional)
    ROOT/<split>/XXXXXX/scene_gt_info.json per instance: visib_fract, ... (optional)
    ROOT/<split>/XXXXXX/{rgb|gray,depth,mask_visib}/...

Ids are BOP's: scene_id = the scene folder number, im_id = the image number, obj_id =
the model number. Poses are model -> camera with the BOP models (for ycbv: the original
YCB-Video model minus its bounding-box centre, in mm).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from u6d_bench.datasets._io import png_size, read_json, require_dir
from u6d_bench.datasets.base import Dataset, _ranges
from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.records import Frame, GTInstance, ObjectModel
from u6d_bench.symmetry.spec import SymmetrySpec

_SCENE_RE = re.compile(r"^\d{6}$")
_MODEL_RE = re.compile(r"^obj_(\d{6})\.(ply|obj|stl|glb)$")
TARGETS_FILE = "test_targets_bop19.json"

#: object names of the BOP datasets whose objects have names (travel into reports)
NAMES: dict[str, dict[int, str]] = {
    "lm": dict(
        enumerate(
            [
                "ape",
                "benchvise",
                "bowl",
                "camera",
                "can",
                "cat",
                "cup",
                "driller",
                "duck",
                "eggbox",
                "glue",
                "holepuncher",
                "iron",
                "lamp",
                "phone",
            ],
            start=1,
        )
    ),
    "ycbv": dict(
        enumerate(
            [
                "002_master_chef_can",
                "003_cracker_box",
                "004_sugar_box",
                "005_tomato_soup_can",
                "006_mustard_bottle",
                "007_tuna_fish_can",
                "008_pudding_box",
                "009_gelatin_box",
                "010_potted_meat_can",
                "011_banana",
                "019_pitcher_base",
                "021_bleach_cleanser",
                "024_bowl",
                "025_mug",
                "035_power_drill",
                "036_wood_block",
                "037_scissors",
                "040_large_marker",
                "051_large_clamp",
                "052_extra_large_clamp",
                "061_foam_brick",
            ],
            start=1,
        )
    ),
}
NAMES["lmo"] = NAMES["lm"]


def _dataset_name(root: Path) -> str:
    return root.resolve().name.lower()


class BopDataset(Dataset):
    """One split of a BOP-format dataset.

    Parameters
    ----------
    root : path
        The dataset folder (holding ``models/`` and the split folders).
    split : str, optional
        Split folder name (``test``, ``val``, ``train_pbr``, ...). Default: ``test`` if
        present, else the only split folder.
    camera : str, optional
        For datasets with per-camera splits (T-LESS ``test_primesense``): the suffix.
    models : str
        Model folder name: ``models`` (default) or ``models_eval``.
    targets : bool or None
        Restrict to the images and objects of ``test_targets_bop19.json``. Default
        (None): when the file exists and the split starts with ``test``.
    name : str, optional
        Dataset name for object names, the bundle name and ``symmetry_specs/<name>``
        (default: the root folder's name, e.g. ``lmo``).
    """

    kind = "bop"

    def __init__(
        self,
        root,
        split=None,
        camera=None,
        *,
        models: str = "models",
        targets: bool | None = None,
        name: str | None = None,
        **kw,
    ) -> None:
        super().__init__(root, split, camera, **kw)
        self.dataset = (name or _dataset_name(self.root)).lower()
        self.models_dir = self.root / models
        available = self.available_splits()
        if split is None:
            split = self._default_split(available)
        full = f"{split}_{camera}" if camera and not split.endswith(f"_{camera}") else split
        if full not in available:
            raise U6DError(
                f"unknown split {full!r} of BOP dataset {self.dataset!r}",
                path=self.root,
                hint="use one of: "
                + (", ".join(available) if available else "(no split folders found)")
                + ".",
            )
        self.split, self.split_dir = full, self.root / full
        scenes = sorted(int(p.name) for p in self.split_dir.iterdir() if _SCENE_RE.match(p.name))
        self._targets = None
        self._use_targets = targets is not False
        tpath = self.root / TARGETS_FILE
        if targets is None:
            targets = tpath.is_file() and full.startswith("test")
            if not tpath.is_file() and full.startswith("test"):
                warnings.warn(
                    f"{tpath} is missing: split {full!r} is read with every GT instance "
                    "of its scenes, not BOP's targets (the BOP protocols score only the "
                    f"instances that file lists); copy {TARGETS_FILE} from the dataset's "
                    f"BOP base archive ({self.dataset}_base.zip) into {self.root} to "
                    "score as BOP does", U6DWarning, stacklevel=2)
        if targets:
            self._targets = self._read_targets(tpath)
            scenes = [s for s in scenes if s in {k[0] for k in self._targets}]
        self._scenes = self._select_scenes(scenes, f"split {full!r}")
        self._cache: dict[tuple[int, str], object] = {}
        self._info: dict | None = None
        #: scenes whose GT was read without a scene_gt_info.json
        self._no_gt_info: set[int] = set()
        #: (scene, image) -> scene_gt.json index of each instance gt() returned
        self._instance_index: dict[tuple[int, int], list[int]] = {}

    # ------------------------------------------------------------------ layout
    def available_splits(self) -> list[str]:
        """Folders of ``root`` that hold BOP scene folders (``000001/...``)."""
        out = []
        for p in sorted(self.root.iterdir()):
            if p.is_dir() and p.name not in ("models", "models_eval", "models_cad"):
                if any(_SCENE_RE.match(c.name) and c.is_dir() for c in p.iterdir()):
                    out.append(p.name)
        return out

    def _default_split(self, available: list[str]) -> str:
        if "test" in available:
            return "test"
        if len(available) == 1:
            return available[0]
        raise U6DError(
            f"BOP dataset {self.dataset!r} has several splits and no 'test'",
            path=self.root,
            hint=f"choose one with --split ({', '.join(available) or 'none found'}).",
        )

    @property
    def name(self) -> str:
        return f"{self.dataset}-{self.split}"

    @property
    def spec_dataset(self) -> str:
        # BOP's ycbv models are centred, so specs of the original YCB-Video models
        # (symmetry_specs/ycbv/) would be off by each model's box centre: keep them apart.
        return "ycbv-bop" if self.dataset == "ycbv" else self.dataset

    def provenance(self) -> dict:
        frame = "bop"
        if self.dataset == "ycbv":
            frame = "bop-ycbv (original YCB-Video model minus its bounding-box centre, mm)"
        return {
            "dataset": self.dataset,
            "model_frame": frame,
            "models": self.models_dir.name,
            "targets": TARGETS_FILE if self._targets is not None else None,
            "scenes": _ranges(self._scenes),
        }

    def scene_dir(self, scene_id: int) -> Path:
        return self.split_dir / f"{scene_id:06d}"

    def _read_targets(self, path: Path) -> dict[tuple[int, int], dict[int, int]]:
        doc = read_json(path, "BOP test targets")
        if not isinstance(doc, list):
            raise U6DError("test targets must be a JSON list", path=path)
        out: dict[tuple[int, int], dict[int, int]] = {}
        for i, t in enumerate(doc):
            try:
                key = (int(t["scene_id"]), int(t["im_id"]))
                out.setdefault(key, {})[int(t["obj_id"])] = int(t.get("inst_count", 1))
            except (KeyError, TypeError, ValueError):
                raise U6DError(
                    f"entry {i} needs scene_id, im_id, obj_id (and inst_count)", path=path
                ) from None
        return out

    def bop_tables(self):
        """What the BOP toolkit reads of this split, raw (:mod:`~u6d_bench.datasets.bop_tables`)."""
        from u6d_bench.datasets.bop_tables import read_bop_tables

        return read_bop_tables(self, use_targets=self._use_targets)

    # ------------------------------------------------------------------ objects
    def models_info(self) -> dict:
        """``models_info.json`` keyed by int obj_id (empty if the file is absent)."""
        if self._info is None:
            path = self.models_dir / "models_info.json"
            if not path.is_file():
                self._info = {}
            else:
                doc = read_json(path, "models_info.json")
                if not isinstance(doc, dict):
                    raise U6DError("models_info.json must be a JSON object", path=path)
                try:
                    self._info = {int(k): v for k, v in doc.items()}
                except ValueError:
                    raise U6DError("models_info.json keys must be object ids", path=path) from None
        return self._info

    def _all_objects(self) -> dict[int, ObjectModel]:
        require_dir(self.models_dir, "BOP models folder", hint="extract the dataset's models.")
        files = {}
        for p in sorted(self.models_dir.iterdir()):
            m = _MODEL_RE.match(p.name)
            if m and int(m.group(1)) not in files:
                files[int(m.group(1))] = p
        info = self.models_info()
        ids = sorted(info) if info else sorted(files)
        if not ids:
            raise U6DError(
                "no models (obj_XXXXXX.ply) in the models folder",
                path=self.models_dir,
                hint="extract the dataset's models.",
            )
        names = NAMES.get(self.dataset, {})
        out = {}
        for oid in ids:
            if oid not in files:
                raise U6DError(
                    f"models_info.json lists object {oid} but obj_{oid:06d}.ply is missing",
                    path=self.models_dir,
                    obj=oid,
                    hint="extract the dataset's models.",
                )
            name = names.get(oid) or str(info.get(oid, {}).get("name", "")) or f"obj_{oid:06d}"
            out[oid] = ObjectModel(obj_id=oid, name=name, mesh_path=files[oid], units="mm")
        return out

    visibility_source = "scene_gt_info.json"

    def missing_visibility_files(self) -> list[Path]:
        return [self.scene_dir(s) / "scene_gt_info.json" for s in sorted(self._no_gt_info)]

    def missing_spec_file(self) -> Path | None:
        path = self.models_dir / "models_info.json"
        return None if path.is_file() else path

    def dataset_specs(self) -> dict[int, SymmetrySpec]:
        """Specs from ``models_info.json`` (an entry without symmetry fields is asymmetric)."""
        path = self.models_dir / "models_info.json"
        out = {}
        for oid, entry in self.models_info().items():
            try:
                out[oid] = SymmetrySpec.from_bop(entry, obj=oid)
            except U6DError as e:
                raise U6DError(e.message, path=path, obj=oid, hint=e.hint) from None
        return out

    def info_diameters_m(self) -> dict[int, float]:
        """Diameters stated in models_info.json, metres (for the mm/m cross-check)."""
        out = {}
        for oid, entry in self.models_info().items():
            if isinstance(entry, dict) and "diameter" in entry:
                try:
                    out[oid] = float(entry["diameter"]) / 1000.0
                except (TypeError, ValueError):
                    pass
        return out

    # ------------------------------------------------------------------ per scene files
    def _scene_json(self, scene_id: int, name: str, required: bool) -> dict | None:
        key = (scene_id, name)
        if key not in self._cache:
            path = self.scene_dir(scene_id) / name
            if not path.is_file():
                if required:
                    raise U6DError(
                        f"{name} not found",
                        path=path,
                        hint="extract the scene again; if the dataset withholds this split's "
                        "GT (some BOP test sets do), it cannot be built into a bundle.",
                    )
                self._cache[key] = None
            else:
                doc = read_json(path, name)
                if not isinstance(doc, dict):
                    raise U6DError(f"{name} must be a JSON object keyed by image id", path=path)
                self._cache[key] = doc
            # keep only the current scene's files: frames are read scene by scene
            for old in [k for k in self._cache if k[0] >= 0 and k[0] != scene_id]:
                del self._cache[old]
        return self._cache[key]

    def _camera_file(self, scene_id: int) -> tuple[dict | None, Path | None]:
        cands = [self.scene_dir(scene_id) / "camera.json"]
        if self.camera:
            cands.append(self.root / f"camera_{self.camera}.json")
        suffix = self.split.split("_", 1)[1] if "_" in self.split else None
        if suffix:
            cands.append(self.root / f"camera_{suffix}.json")
        cands.append(self.root / "camera.json")
        for p in cands:
            if p.is_file():
                key = (-1, str(p))
                if key not in self._cache:
                    doc = read_json(p, "camera file")
                    if not isinstance(doc, dict):
                        raise U6DError("camera file must be a JSON object", path=p)
                    self._cache[key] = doc
                return self._cache[key], p
        return None, None

    def frames(self) -> Iterator[Frame]:
        for s in self._scenes:
            sdir = require_dir(self.scene_dir(s), f"scene folder {s:06d}")
            gt = self._scene_json(s, "scene_gt.json", required=True)
            cams = self._scene_json(s, "scene_camera.json", required=False)
            cam, cam_path = self._camera_file(s)
            if cams is None and cam is None:
                raise U6DError(
                    "no camera intrinsics: neither scene_camera.json nor a camera.json",
                    path=sdir,
                    hint="extract the dataset's camera.json (or the scene's scene_camera.json).",
                )
            try:
                ims = sorted(int(k) for k in gt)
            except ValueError:
                raise U6DError(
                    "scene_gt.json keys must be image ids", path=sdir / "scene_gt.json"
                ) from None
            if self._targets is not None:
                ims = [i for i in ims if (s, i) in self._targets]
            rgb_dir = next((sdir / d for d in ("rgb", "gray") if (sdir / d).is_dir()), None)
            ext = ".png"
            if rgb_dir is not None:
                first = next((p for p in rgb_dir.iterdir() if p.suffix), None)
                ext = first.suffix if first is not None else ext
            size = None
            if cam is not None and "width" in cam and "height" in cam:
                try:
                    size = int(cam["width"]), int(cam["height"])
                except (TypeError, ValueError):
                    raise U6DError("width and height must be integers", path=cam_path) from None
            for im in ims:
                K, scale = self._intrinsics(s, im, cams, cam, cam_path)
                rgb = (rgb_dir or sdir / "rgb") / f"{im:06d}{ext}"
                if size is None:
                    size = png_size(rgb) or png_size(sdir / "depth" / f"{im:06d}.png")
                    if size is None:
                        raise U6DError(
                            "image size unknown: no camera.json with width/height and no "
                            "readable PNG to take it from",
                            path=sdir,
                            hint="add the dataset's camera.json.",
                        )
                yield Frame(
                    scene_id=s,
                    im_id=im,
                    K=K,
                    width=size[0],
                    height=size[1],
                    rgb_path=rgb,
                    depth_path=sdir / "depth" / f"{im:06d}.png",
                    mask_path=sdir / "mask_visib",
                    depth_scale_mm=scale,
                    camera=self.camera or "",
                )

    def _intrinsics(self, s, im, cams, cam, cam_path) -> tuple[np.ndarray, float]:
        if cams is not None:
            path = self.scene_dir(s) / "scene_camera.json"
            entry = cams.get(str(im))
            if entry is None:
                raise U6DError(
                    f"image {im} has no entry", path=path, hint="extract the scene again."
                )
            try:
                K = np.asarray(entry["cam_K"], dtype=np.float64).reshape(3, 3)
                scale = float(entry.get("depth_scale", (cam or {}).get("depth_scale", 1.0)))
            except (KeyError, TypeError, ValueError):
                raise U6DError(f"image {im}: cam_K must be 9 numbers", path=path) from None
        else:
            try:
                K = np.array(
                    [[cam["fx"], 0.0, cam["cx"]], [0.0, cam["fy"], cam["cy"]], [0.0, 0.0, 1.0]],
                    dtype=np.float64,
                )
                scale = float(cam.get("depth_scale", 1.0))
            except (KeyError, TypeError, ValueError):
                raise U6DError("camera file needs fx, fy, cx, cy", path=cam_path) from None
        if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise U6DError(f"image {im}: invalid intrinsics {K.tolist()}", path=cam_path)
        return K, scale

    # ------------------------------------------------------------------ GT
    def _gt(self, frame: Frame) -> list[GTInstance]:
        s, im = frame.scene_id, frame.im_id
        path = self.scene_dir(s) / "scene_gt.json"
        entries = self._scene_json(s, "scene_gt.json", required=True).get(str(im))
        if entries is None:
            raise U6DError(f"image {im} has no entry", path=path)
        if not isinstance(entries, list):
            raise U6DError(f"image {im}: expected a list of instances", path=path)
        info = self._scene_json(s, "scene_gt_info.json", required=False)
        if info is None:
            self._no_gt_info.add(s)
        info_entries = None if info is None else info.get(str(im))
        objs = self.all_objects()
        wanted = None if self._targets is None else self._targets.get((s, im), {})
        rows, index = [], []
        for k, e in enumerate(entries):
            try:
                oid = int(e["obj_id"])
                R = np.asarray(e["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
                t = np.asarray(e["cam_t_m2c"], dtype=np.float64).reshape(3) / 1000.0
            except (KeyError, TypeError, ValueError):
                raise U6DError(
                    f"image {im}, instance {k}: needs obj_id, cam_R_m2c (9 numbers), "
                    "cam_t_m2c (3 numbers, mm)",
                    path=path,
                ) from None
            if self._obj_filter is not None and oid not in self._obj_filter:
                continue
            if oid not in objs:
                raise self._unknown_object(oid, path)
            if wanted is not None and oid not in wanted:
                continue
            if not (np.isfinite(t).all() and np.isfinite(R).all()):
                raise U6DError(f"image {im}, instance {k}: pose not finite", path=path, obj=oid)
            vf = float("nan")
            if info_entries is not None and k < len(info_entries):
                try:
                    vf = float(info_entries[k].get("visib_fract", float("nan")))
                except (AttributeError, TypeError, ValueError):
                    pass
            rows.append((oid, R, t, vf))
            index.append(k)
        self._instance_index[(s, im)] = index
        if not rows:
            return []
        Rs = self._rotations(
            np.array([r[1] for r in rows]),
            path=path,
            obj_ids=[r[0] for r in rows],
            what=f"image {im} cam_R_m2c",
        )
        out = [GTInstance(s, im, oid, Rs[k], t, vf) for k, (oid, _, t, vf) in enumerate(rows)]
        return out

    def mask(self, frame: Frame, k: int, gt: GTInstance | None = None):
        """Visible mask (H, W) bool of the ``k``-th instance of ``gt(frame)``.

        BOP names masks by the instance's position in ``scene_gt.json``, which differs
        from ``k`` when targets or ``obj_ids`` drop instances: this maps one to the other.
        """
        from u6d_bench.datasets.images import read_mask

        key = (frame.scene_id, frame.im_id)
        if key not in self._instance_index:
            self._gt(frame)
        return read_mask(frame, instance=self._instance_index[key][k])
