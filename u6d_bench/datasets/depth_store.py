"""What VSD needs beyond a bundle's tables: the test images' depth and the model meshes.

Two sources give the same thing (:class:`DepthSource`):

- a bundle built with ``--with-depth`` (:func:`vsd_members` writes, :class:`BundleDepth`
  reads lazily, one image at a time, checking each member's sha256 against the
  manifest) with the members

  ``vsd/index.json``
      ``dataset`` (its name: sets delta), ``mesh_source`` (the model folder the meshes
      came from), per image ``scene_id``, ``im_id``, ``depth_scale_mm`` (pixel value x
      scale = mm), ``K`` (as ``images/K.npy``) and the member holding its depth;
  ``vsd/depth/SSSSSS_IIIIII.npy``
      the depth image's raw pixel values (uint16 as in the PNG; zip-deflated), only for
      images with GT;
  ``vsd/mesh/OOOOOO_vertices.npy``, ``..._faces.npy``
      each object's mesh (metres, float64; int32 faces), from ``models_eval/`` where the
      tree has it (the toolkit renders those), else the models the bundle was built from;

- a BOP tree on disk (:class:`TreeDepth`, ``u6d-eval --data ROOT``): ``depth/`` PNGs,
  ``scene_camera.json``'s ``depth_scale`` and ``models_eval/`` (else ``models/``).
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError

PREFIX = "vsd/"
INDEX = "vsd/index.json"
DEPTH_PREFIX = "vsd/depth/"
NO_DEPTH_HINT = (
    "rebuild the bundle with depth (`u6d-bench build bop ROOT --with-depth -o X.u6d`), or "
    "read it from the dataset tree (`u6d-eval ... --bop19 --data ROOT`); `--no-vsd` scores "
    "BOP19 without AR_VSD."
)


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), version=(1, 0), allow_pickle=False)
    return buf.getvalue()


def _read_png(path: Path) -> np.ndarray:
    if not path.is_file():
        raise U6DError("depth image not found", path=path,
                       hint="extract the dataset's depth images, or build without depth "
                       "(--no-depth; BOP19's AR_VSD then needs --data ROOT).")
    try:
        from PIL import Image

        with Image.open(path) as im:
            im.load()
            a = np.asarray(im)
    except Exception as e:  # PIL raises OSError, SyntaxError, ValueError on broken files
        raise U6DError(f"cannot read depth image ({type(e).__name__}: {e})", path=path,
                       hint="re-extract the file.") from None
    if a.ndim != 2:
        raise U6DError(f"depth image has shape {a.shape}; expected one channel", path=path)
    return a


def eval_mesh_path(root: Path, models_dir: Path, obj_id: int) -> Path | None:
    """``models_eval/obj_XXXXXX.ply`` when the tree has it (BOP evaluates on those)."""
    p = Path(root) / "models_eval" / f"obj_{obj_id:06d}.ply"
    return p if p.is_file() else None


def _mesh_m(obj, root: Path | None) -> tuple[np.ndarray, np.ndarray, str]:
    from u6d_bench.geometry.mesh import load_mesh

    path, units, source = obj.mesh_path, obj.units, "models"
    if root is not None:
        ev = eval_mesh_path(root, None, obj.obj_id)
        if ev is not None:
            path, units, source = ev, "mm", "models_eval"
    if path is None:
        raise U6DError("object has no mesh file: VSD cannot render it", obj=obj.obj_id)
    if root is not None and not Path(path).is_absolute():
        path = Path(root) / path
    mesh = load_mesh(path, units=units)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) == 0:
        raise U6DError("model has no triangles: VSD cannot render it", path=path,
                       obj=obj.obj_id)
    return np.asarray(mesh.vertices, dtype=np.float64), faces, source


def vsd_members(dataset, objects: dict, gt, *, dataset_name: str = "") -> dict[str, bytes]:
    """The ``vsd/`` members of a bundle: depth of every image with GT, and the meshes.

    Parameters
    ----------
    dataset : Dataset
        The loader the bundle is built from (its frames give depth paths and scales).
    objects : dict[int, ObjectModel]
        The bundle's objects (their meshes, unless the tree has ``models_eval/``).
    gt : GTTable
        The bundle's GT: only its images get depth.
    dataset_name : str
        Recorded for VSD's delta (``itodd``: 5 mm).
    """
    root = Path(dataset.root)
    wanted = set(zip(np.asarray(gt.scene_id).tolist(), np.asarray(gt.im_id).tolist()))
    members: dict[str, bytes] = {}
    entries = []
    for fr in dataset.frames():
        key = (int(fr.scene_id), int(fr.im_id))
        if key not in wanted:
            continue
        if fr.depth_path is None:
            raise U6DError("this dataset layout has no depth images", path=root,
                           hint="build without --with-depth.")
        raw = _read_png(Path(fr.depth_path))
        name = f"{DEPTH_PREFIX}{key[0]:06d}_{key[1]:06d}.npy"
        members[name] = _npy(raw)
        entries.append({"scene_id": key[0], "im_id": key[1],
                        "depth_scale_mm": float(fr.depth_scale_mm),
                        "K": np.asarray(fr.K, dtype=np.float64).reshape(-1).tolist(),
                        "member": name})
    sources = set()
    for oid in sorted(int(k) for k in objects):
        V, F, src = _mesh_m(objects[oid], root)
        sources.add(src)
        members[f"{PREFIX}mesh/{oid:06d}_vertices.npy"] = _npy(V)
        members[f"{PREFIX}mesh/{oid:06d}_faces.npy"] = _npy(F.astype(np.int32))
    index = {"dataset": dataset_name, "mesh_source": "+".join(sorted(sources)),
             "depth_units": "raw pixel values x depth_scale_mm = mm", "images": entries}
    members[INDEX] = (json.dumps(index, sort_keys=True, indent=1) + "\n").encode("utf-8")
    return members


class DepthSource:
    """Depth images and meshes for VSD (see the module docstring)."""

    dataset: str = ""
    where: str = ""

    def depth_m(self, scene_id: int, im_id: int) -> np.ndarray:
        """(H, W) float64 depth of one test image, metres, 0 = missing."""
        raise NotImplementedError

    def mesh(self, obj_id: int) -> tuple[np.ndarray, np.ndarray]:
        """((V, 3) float64 metres, (F, 3) int64) of one object."""
        raise NotImplementedError


class BundleDepth(DepthSource):
    """The ``vsd/`` members of a bundle file, read on demand and checksum-verified."""

    def __init__(self, bundle):
        self.path = Path(bundle.path) if bundle.path is not None else None
        self._sums = dict(bundle.manifest.get("members", {}))
        self._zip: zipfile.ZipFile | None = None
        if self.path is None or INDEX not in self._sums:
            raise U6DError(
                "this bundle holds no depth images: BOP19's AR_VSD needs them",
                path=self.path, hint=NO_DEPTH_HINT)
        doc = json.loads(self._read(INDEX).decode("utf-8"))
        self.dataset = str(doc.get("dataset", ""))
        self.where = f"bundle {self.path.name}"
        self._images = {(int(e["scene_id"]), int(e["im_id"])): e for e in doc["images"]}
        self._meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _read(self, name: str) -> bytes:
        if name not in self._sums:
            raise U6DError(f"bundle member {name} is missing", path=self.path,
                           hint="rebuild the bundle with `u6d-bench build --with-depth`.")
        try:
            if self._zip is None:  # one handle for every read (re-opening re-parses it)
                self._zip = zipfile.ZipFile(self.path)
            blob = self._zip.read(name)
        except (KeyError, zipfile.BadZipFile, OSError, EOFError) as e:
            raise U6DError(f"bundle member {name} cannot be read ({e})", path=self.path,
                           hint="the bundle is damaged: rebuild it or copy it again.") from None
        if hashlib.sha256(blob).hexdigest() != self._sums[name]:
            raise U6DError(f"checksum of bundle member {name} does not match the manifest",
                           path=self.path, hint="the bundle is corrupt or was modified: "
                           "rebuild it with `u6d-bench build`.")
        return blob

    def close(self) -> None:
        """Close the bundle file (reads reopen it)."""
        if self._zip is not None:
            self._zip.close()
            self._zip = None

    def __del__(self):
        self.close()

    def _array(self, name: str) -> np.ndarray:
        try:
            return np.lib.format.read_array(io.BytesIO(self._read(name)), allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise U6DError(f"bundle member {name} is not a valid .npy ({e})",
                           path=self.path) from None

    def depth_m(self, scene_id: int, im_id: int) -> np.ndarray:
        e = self._images.get((int(scene_id), int(im_id)))
        if e is None:
            raise U6DError(f"the bundle has no depth for scene {scene_id} image {im_id}",
                           path=self.path, hint=NO_DEPTH_HINT)
        raw = self._array(e["member"])
        return raw.astype(np.float64) * (float(e["depth_scale_mm"]) / 1000.0)

    def mesh(self, obj_id: int) -> tuple[np.ndarray, np.ndarray]:
        oid = int(obj_id)
        if oid not in self._meshes:
            V = self._array(f"{PREFIX}mesh/{oid:06d}_vertices.npy").astype(np.float64)
            F = self._array(f"{PREFIX}mesh/{oid:06d}_faces.npy").astype(np.int64)
            self._meshes[oid] = (V, F)
        return self._meshes[oid]


class TreeDepth(DepthSource):
    """Depth and meshes read from a BOP tree (``u6d-eval --data ROOT``)."""

    def __init__(self, root, split: str | None = None, dataset: str | None = None):
        from u6d_bench.datasets.bop import BopDataset

        self.ds = BopDataset(root, split, targets=False)
        self.dataset = dataset or self.ds.dataset
        self.where = f"tree {self.ds.root}"
        self._frames: dict[tuple[int, int], object] | None = None
        self._meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def depth_m(self, scene_id: int, im_id: int) -> np.ndarray:
        if self._frames is None:
            self._frames = {(f.scene_id, f.im_id): f for f in self.ds.frames()}
        fr = self._frames.get((int(scene_id), int(im_id)))
        if fr is None:
            raise U6DError(f"scene {scene_id} image {im_id} is not in split "
                           f"{self.ds.split!r}", path=self.ds.root,
                           hint="pass the tree the bundle was built from.")
        raw = _read_png(Path(fr.depth_path))
        return raw.astype(np.float64) * (float(fr.depth_scale_mm) / 1000.0)

    def mesh(self, obj_id: int) -> tuple[np.ndarray, np.ndarray]:
        oid = int(obj_id)
        if oid not in self._meshes:
            objs = self.ds.all_objects()
            if oid not in objs:
                raise U6DError("object has no model in the tree", path=self.ds.models_dir,
                               obj=oid)
            V, F, _ = _mesh_m(objs[oid], self.ds.root)
            self._meshes[oid] = (V, F)
        return self._meshes[oid]


def open_depth(bundle, data_root=None, split: str | None = None) -> DepthSource:
    """The depth source for VSD: the tree at ``data_root`` if given, else the bundle's
    ``vsd/`` members (a U6DError naming both fixes when it has none)."""
    if data_root is not None:
        name = str(bundle.manifest.get("dataset", "")) or None
        return TreeDepth(data_root, split or bundle.manifest.get("source_split") or None, name)
    return BundleDepth(bundle)
