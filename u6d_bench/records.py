"""The small records every layer passes around: objects, frames, GT and estimates.

Per-instance dataclasses (``GTInstance``, ``Estimate``) are for loaders and estimators
that produce a few at a time; the evaluator works on the column tables (``GTTable``,
``ResultTable``, ``ImageTable``), arrays inside, never lists of per-row objects.
All lengths are metres; ``t_m`` in names says so.
"""

from __future__ import annotations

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
