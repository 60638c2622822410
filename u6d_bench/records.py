"""The small records every layer passes around: objects, frames, GT, estimates, bundles.

Per-instance dataclasses (``GTInstance``, ``Estimate``) are for loaders and estimators
that produce a few at a time; the evaluator works on the column tables (``GTTable``,
``ResultTable``, ``ImageTable``), arrays inside, never lists of per-row objects.
All lengths are metres; ``t_m`` in names says so.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from u6d_bench.symmetry.spec import SymmetrySpec


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """An object of a benchmark.

    Parameters
    ----------
    obj_id : int
        The dataset's own id (GraspNet 0-based, BOP 1-based, YCB-V 1-based class index).
    name : str
        Human-readable name (travels with the id into every report).
    mesh_path : Path or None
        The model file as the dataset ships it.
    units : str
        Units of the mesh file, "m" or "mm" (the loader converts; everything here is m).
    spec : SymmetrySpec
        The object's pose ambiguity, model frame, metres.
    points : (N, 3) float or None
        Evaluation points in the model frame, metres (a bundle always has them).
    diameter_m : float
        Largest distance between two model vertices, metres (NaN if unknown).
    box_diagonal_m : float
        Diagonal of the model's axis-aligned bounding box in its own frame, metres.
    """

    obj_id: int
    name: str = ""
    mesh_path: Path | None = None
    units: str = "m"
    spec: SymmetrySpec = field(default_factory=SymmetrySpec.none)
    points: np.ndarray | None = None
    diameter_m: float = float("nan")
    box_diagonal_m: float = float("nan")

    def load_mesh(self):
        """The mesh in metres (trimesh), loaded from ``mesh_path``."""
        from u6d_bench.geometry.mesh import load_mesh

        if self.mesh_path is None:
            from u6d_bench.errors import U6DError

            raise U6DError("object has no mesh file", obj=self.obj_id)
        return load_mesh(self.mesh_path, units=self.units)


@dataclass(frozen=True, eq=False)
class Frame:
    """One image of a split. Paths may be None where a layout has no such file.

    ``depth_scale_mm``: depth pixel value x scale = millimetres (BOP's ``depth_scale``;
    GraspNet 1.0, YCB-V 0.1).
    """

    scene_id: int
    im_id: int
    K: np.ndarray
    width: int
    height: int
    rgb_path: Path | None = None
    depth_path: Path | None = None
    mask_path: Path | None = None
    depth_scale_mm: float = 1.0
    camera: str = ""


@dataclass(frozen=True, eq=False)
class GTInstance:
    """One ground-truth object instance in one image (model -> camera, metres)."""

    scene_id: int
    im_id: int
    obj_id: int
    R: np.ndarray
    t_m: np.ndarray
    visib_fract: float = float("nan")


@dataclass(frozen=True, eq=False)
class Estimate:
    """One pose estimate (model -> camera, metres); ``time_s`` is the image's time."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t_m: np.ndarray
    time_s: float = -1.0


@dataclass(frozen=True, eq=False)
class GTTable:
    """All GT instances of a split as columns: G rows."""

    scene_id: np.ndarray  # (G,) int64
    im_id: np.ndarray  # (G,) int64
    obj_id: np.ndarray  # (G,) int64
    R: np.ndarray  # (G, 3, 3) float64
    t_m: np.ndarray  # (G, 3) float64
    visib_fract: np.ndarray  # (G,) float64, NaN where unknown

    def __len__(self) -> int:
        return len(self.obj_id)

    @classmethod
    def from_instances(cls, instances: list[GTInstance]) -> GTTable:
        n = len(instances)
        return cls(
            scene_id=np.array([g.scene_id for g in instances], dtype=np.int64).reshape(n),
            im_id=np.array([g.im_id for g in instances], dtype=np.int64).reshape(n),
            obj_id=np.array([g.obj_id for g in instances], dtype=np.int64).reshape(n),
            R=np.array([g.R for g in instances], dtype=np.float64).reshape(n, 3, 3),
            t_m=np.array([g.t_m for g in instances], dtype=np.float64).reshape(n, 3),
            visib_fract=np.array([g.visib_fract for g in instances], dtype=np.float64).reshape(n),
        )


@dataclass(frozen=True, eq=False)
class ImageTable:
    """Per-image camera data of a split: I rows."""

    scene_id: np.ndarray  # (I,) int64
    im_id: np.ndarray  # (I,) int64
    K: np.ndarray  # (I, 3, 3) float64
    width: np.ndarray  # (I,) int64
    height: np.ndarray  # (I,) int64

    def __len__(self) -> int:
        return len(self.im_id)


@dataclass(frozen=True, eq=False)
class ResultTable:
    """Parsed estimates of a result file: E rows, metres, with source line numbers."""

    scene_id: np.ndarray  # (E,) int64
    im_id: np.ndarray  # (E,) int64
    obj_id: np.ndarray  # (E,) int64
    score: np.ndarray  # (E,) float64
    R: np.ndarray  # (E, 3, 3) float64
    t_m: np.ndarray  # (E, 3) float64
    time_s: np.ndarray  # (E,) float64, -1 where unknown
    line: np.ndarray  # (E,) int64, 1-based line in the file (0 if not from a file)
    #: the file's values as written, for the BOP modes (None: same as R / t_m x 1000)
    R_raw: np.ndarray | None = None  # (E, 3, 3) float64, never re-orthonormalised
    t_mm: np.ndarray | None = None  # (E, 3) float64, the file's millimetres

    def __len__(self) -> int:
        return len(self.obj_id)

    @cached_property
    def keys(self) -> np.ndarray:
        """(E, 3) int64 of (scene_id, im_id, obj_id)."""
        return np.stack([self.scene_id, self.im_id, self.obj_id], axis=1)

    @classmethod
    def from_estimates(cls, estimates: list[Estimate]) -> ResultTable:
        n = len(estimates)
        return cls(
            scene_id=np.array([e.scene_id for e in estimates], dtype=np.int64).reshape(n),
            im_id=np.array([e.im_id for e in estimates], dtype=np.int64).reshape(n),
            obj_id=np.array([e.obj_id for e in estimates], dtype=np.int64).reshape(n),
            score=np.array([e.score for e in estimates], dtype=np.float64).reshape(n),
            R=np.array([e.R for e in estimates], dtype=np.float64).reshape(n, 3, 3),
            t_m=np.array([e.t_m for e in estimates], dtype=np.float64).reshape(n, 3),
            time_s=np.array([e.time_s for e in estimates], dtype=np.float64).reshape(n),
            line=np.zeros(n, dtype=np.int64),
        )


# ---------------------------------------------------------------------- the bundle
#: manifest fields that say how and where a bundle was built, not what it holds: written
#: to the bundle's ``provenance.json``, outside its content id (docs/datasets.md)
PROVENANCE_KEYS = ("command", "source_root", "package_version", "spec_sources")


@dataclass(frozen=True, eq=False)
class Manifest(Mapping):
    """A bundle's manifest: typed fields, and read access by key like the dict it was.

    ``content`` is ``manifest.json`` as stored (what the bundle's id covers);
    ``provenance`` is ``provenance.json`` (command line, dataset folder, package
    version, where each symmetry spec came from; not covered). Key access
    (``manifest["counts"]``, ``manifest.get("source_root")``) looks in both, so code
    written for the single manifest dict of older bundles keeps working.

    Parameters
    ----------
    split : str
        The name the bundle registers under (e.g. ``novel``).
    source : str
        The dataset kind it was built from (graspnet, ycbv, bop, synthetic).
    source_split : str or None
        The loader's split (e.g. ``test``).
    camera : str
        The camera, where the dataset has several.
    format_version : int
        The bundle format version.
    package_version : str
        The u6d-bench version that built it (provenance).
    counts : dict
        objects, images, scenes, gt_instances.
    members : dict
        member name -> sha256 of its bytes (every member but the two manifests).
    command : str
        The command line that built it (provenance).
    source_root : str or None
        The dataset folder it was built from (provenance).
    content : dict
        Every field of ``manifest.json``.
    provenance : dict
        Every field of ``provenance.json`` (empty for bundles written before it existed,
        whose ``manifest.json`` holds these fields itself).
    """

    split: str = ""
    source: str = ""
    source_split: str | None = None
    camera: str = ""
    format_version: int = 0
    package_version: str = ""
    counts: dict = field(default_factory=dict)
    members: dict = field(default_factory=dict)
    command: str = ""
    source_root: str | None = None
    content: dict = field(default_factory=dict, repr=False)
    provenance: dict = field(default_factory=dict, repr=False)
    _flat: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        flat = {**self.provenance, **self.content}
        # directly constructed (no content dict): the typed fields are the mapping
        for name in ("split", "source", "source_split", "camera", "format_version",
                     "package_version", "counts", "members", "command", "source_root"):
            value = getattr(self, name)
            if name not in flat and value not in ("", None, 0, {}):
                flat[name] = value
        object.__setattr__(self, "_flat", flat)

    @classmethod
    def from_dict(cls, content: Mapping, provenance: Mapping | None = None) -> Manifest:
        """A manifest from ``manifest.json`` (and ``provenance.json``) as read.

        An old single manifest (provenance fields inside ``content``) works too."""
        content, provenance = dict(content), dict(provenance or {})
        flat = {**provenance, **content}

        def text(key: str) -> str:
            v = flat.get(key)
            return "" if v is None else str(v)

        version = flat.get("format_version")
        return cls(
            split=text("split"),
            source=text("source"),
            source_split=None if flat.get("source_split") is None else text("source_split"),
            camera=text("camera"),
            format_version=version if isinstance(version, int) else 0,
            package_version=text("package_version"),
            counts=dict(flat.get("counts") or {}),
            members=dict(flat.get("members") or {}),
            command=text("command"),
            source_root=flat.get("source_root") or None,
            content=content,
            provenance=provenance,
        )

    def to_dict(self) -> dict:
        """Every field, content and provenance, as one dict (the old manifest's shape)."""
        return dict(self._flat)

    def __getitem__(self, key: str):
        return self._flat[key]

    def __iter__(self):
        return iter(self._flat)

    def __len__(self) -> int:
        return len(self._flat)


@dataclass(frozen=True, eq=False)
class Bundle:
    """A loaded, checksum-verified bundle (read by :func:`u6d_bench.datasets.load_bundle`).

    Parameters
    ----------
    manifest : Manifest
        The manifest (a plain dict is turned into a :class:`Manifest`).
    objects : dict[int, ObjectModel]
        Every object of the split: ``points`` (N, 3) m, ``diameter_m``, ``box_diagonal_m``,
        ``spec`` (model frame, metres).
    gt : GTTable
        All GT instances, sorted by (scene_id, im_id, obj_id).
    images : ImageTable
        Every image of the split (also those without GT), sorted by (scene_id, im_id).
    path : Path or None
        The file it was read from.
    sha256 : str
        The bundle's id, which names exactly what a score was computed on: the sha256 of
        its ``manifest.json``, which lists the sha256 of every content member, so it
        covers the content only (GT, images, objects, points, specs, BOP tables, depth),
        never the provenance (command, folders, package version). Bundles written before
        ``provenance.json`` existed keep their old id, the sha256 of the file.
    bop : object
        The raw BOP inputs of the BOP modes (a ``BopTables``; None: not a BOP tree, or a
        format-1 bundle).
    """

    manifest: Manifest
    objects: dict[int, ObjectModel]
    gt: GTTable
    images: ImageTable
    path: Path | None = None
    sha256: str = ""
    bop: object = None

    def __post_init__(self) -> None:
        if not isinstance(self.manifest, Manifest):
            object.__setattr__(self, "manifest", Manifest.from_dict(self.manifest or {}))

    @property
    def split(self) -> str:
        """The name the bundle registers under (e.g. ``novel``)."""
        return self.manifest.split

    @property
    def source(self) -> str:
        """The dataset kind it was built from (graspnet, ycbv, bop, synthetic)."""
        return self.manifest.source

    @property
    def camera(self) -> str:
        return self.manifest.camera

    @cached_property
    def names(self) -> dict[int, str]:
        """obj_id -> name."""
        return {i: o.name for i, o in self.objects.items()}

    @cached_property
    def image_keys(self) -> np.ndarray:
        """(I, 2) int64 of (scene_id, im_id), the images table's order."""
        return np.stack([self.images.scene_id, self.images.im_id], axis=1)

    @cached_property
    def gt_keys(self) -> np.ndarray:
        """(G, 3) int64 of (scene_id, im_id, obj_id), the GT table's order."""
        return np.stack([self.gt.scene_id, self.gt.im_id, self.gt.obj_id], axis=1)

    def image_K(self, scene_id: int, im_id: int) -> np.ndarray:
        """The (3, 3) intrinsics of one image (U6DError if the image is not in the split)."""
        hit = np.flatnonzero((self.images.scene_id == scene_id) & (self.images.im_id == im_id))
        if len(hit) == 0:
            from u6d_bench.errors import U6DError

            raise U6DError(
                f"image scene_id={scene_id} im_id={im_id} is not in split {self.split!r}",
                path=self.path,
            )
        return self.images.K[hit[0]]

    def __repr__(self) -> str:
        # One line (the dataclass's repr printed every array: ~300 lines for LM-O).
        scenes = len(np.unique(self.images.scene_id))
        parts = [f"{self.split!r}", f"source={self.source or '?'}"]
        if self.manifest.source_split:
            parts.append(f"source_split={self.manifest.source_split}")
        parts += [f"{len(self.objects)} objects", f"{len(self.images)} images in {scenes} "
                  f"scene{'s' if scenes != 1 else ''}", f"{len(self.gt)} GT instances"]
        if self.bop is not None:
            parts.append("BOP tables")
        if self.sha256:
            parts.append(f"sha256 {self.sha256[:12]}")
        if self.path is not None:
            parts.append(f"path={str(self.path)!r}")
        return f"Bundle({', '.join(parts)})"

    def summary(self) -> dict:
        """Counts for ``u6d-bench info``."""
        per_obj = {int(i): int(n) for i, n in zip(*np.unique(self.gt.obj_id, return_counts=True))}
        return {
            "objects": len(self.objects),
            "images": len(self.images),
            "scenes": int(len(np.unique(self.images.scene_id))),
            "gt_instances": len(self.gt),
            "gt_per_object": per_obj,
        }
