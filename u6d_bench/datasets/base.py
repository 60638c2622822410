"""What every dataset loader provides (pick one by kind: :mod:`u6d_bench.datasets.registry`).

A loader turns one on-disk layout into the shared records: ``objects()`` ->
``{obj_id: ObjectModel}``, ``frames()`` -> the split's images as :class:`Frame` (no image
is read: paths only), ``gt(frame)`` -> that image's :class:`GTInstance` list (metres,
model -> camera). Loaders only read, and they read lazily: listing frames touches only
the small per-scene files (camera intrinsics, the GT index), never an image.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np

from u6d_bench.datasets._io import ROTATION_EXACT_TOL, as_rotations
from u6d_bench.errors import U6DError
from u6d_bench.records import Frame, GTInstance, ObjectModel
from u6d_bench.symmetry.spec import SymmetrySpec


class Dataset(ABC):
    """Base class of the loaders.

    Parameters
    ----------
    root : str or Path
        The dataset's root folder as distributed.
    split : str, optional
        The loader's split name (default: the loader's test split).
    camera : str, optional
        Camera, where a dataset has several (default: the loader's default).
    scenes : iterable of int, optional
        Restrict to these scene ids (each must belong to the split).
    obj_ids : iterable of int, optional
        Restrict objects and GT to these ids (each must be an object of the split).
    """

    #: the ``kind`` accepted by ``open_dataset`` and ``u6d-bench build`` (its entry in
    #: :data:`u6d_bench.datasets.registry.KINDS`)
    kind: ClassVar[str] = ""

    def __init__(
        self,
        root: str | Path,
        split: str | None = None,
        camera: str | None = None,
        *,
        scenes: Iterable[int] | None = None,
        obj_ids: Iterable[int] | None = None,
    ) -> None:
        self.root = Path(root)
        if not self.root.exists():
            raise U6DError(
                f"{self.kind} dataset folder not found",
                path=self.root,
                hint="give the folder the dataset was extracted to (docs/datasets.md).",
            )
        if not self.root.is_dir():
            raise U6DError(f"{self.kind} dataset root is not a folder", path=self.root)
        self.split = split
        self.camera = camera
        self._scene_filter = None if scenes is None else sorted({int(s) for s in scenes})
        self._obj_filter = None if obj_ids is None else sorted({int(i) for i in obj_ids})
        self._objects: dict[int, ObjectModel] | None = None
        self._all: dict[int, ObjectModel] | None = None
        #: GT rotations repaired to the nearest rotation, and the largest error seen
        self.rotations_repaired = 0
        self.max_rotation_error = 0.0

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def _all_objects(self) -> dict[int, ObjectModel]:
        """Every object of the split, ``spec`` as far as the dataset itself says."""

    @abstractmethod
    def frames(self) -> Iterator[Frame]:
        """The split's images in (scene_id, im_id) order; reads no image."""

    @abstractmethod
    def _gt(self, frame: Frame) -> list[GTInstance]:
        """All GT instances of ``frame`` (before the obj_ids filter)."""

    # ------------------------------------------------------------------ provided
    @property
    def name(self) -> str:
        """The split name a bundle of this loader registers under (e.g. ``novel``)."""
        return str(self.split)

    @property
    def spec_dataset(self) -> str:
        """The folder name under ``symmetry_specs/`` holding this dataset's specs."""
        return self.kind

    def provenance(self) -> dict:
        """Manifest fields that say what was read (model frame, units, ...)."""
        return {}

    def dataset_specs(self) -> dict[int, SymmetrySpec]:
        """Specs the dataset ships itself (BOP ``models_info.json``); empty if none."""
        return {}

    def missing_spec_file(self) -> Path | None:
        """The file this layout ships its symmetries in, when it is absent; else None."""
        return None

    #: the file GT visibility (``visib_fract``) comes from; None: the layout has none
    visibility_source: ClassVar[str | None] = None

    def missing_visibility_files(self) -> list[Path]:
        """Files that would give ``visib_fract`` but are absent (after :meth:`gt` ran)."""
        return []

    def all_objects(self) -> dict[int, ObjectModel]:
        """Every object of the split, ignoring the ``obj_ids`` filter (cached)."""
        if self._all is None:
            self._all = self._all_objects()
        return self._all

    def objects(self) -> dict[int, ObjectModel]:
        """The split's objects, obj_id -> ObjectModel (mesh path, units, name)."""
        if self._objects is None:
            objs = self.all_objects()
            if self._obj_filter is not None:
                unknown = [i for i in self._obj_filter if i not in objs]
                if unknown:
                    raise U6DError(
                        f"object ids {unknown} are not objects of {self.kind} split "
                        f"{self.split!r} (it has {sorted(objs)})",
                        hint="pick ids from that list.",
                    )
                objs = {i: objs[i] for i in self._obj_filter}
            self._objects = objs
        return self._objects

    def gt(self, frame: Frame) -> list[GTInstance]:
        """GT instances of one image (metres, model -> camera)."""
        inst = self._gt(frame)
        if self._obj_filter is not None:
            keep = set(self._obj_filter)
            inst = [g for g in inst if g.obj_id in keep]
        return inst

    def _rotations(self, R, *, path: Path, obj_ids, what: str) -> np.ndarray:
        """Checked GT rotations of one file (:func:`~u6d_bench.datasets._io.as_rotations`),
        counting the repaired ones."""
        R, err = as_rotations(R, path=path, obj_ids=obj_ids, what=what)
        if len(err):
            self.rotations_repaired += int((err > ROTATION_EXACT_TOL).sum())
            self.max_rotation_error = max(self.max_rotation_error, float(err.max()))
        return R

    def rotation_stats(self) -> dict:
        """Manifest fields: how many GT rotations were re-orthonormalised."""
        return {
            "gt_rotations_repaired": self.rotations_repaired,
            "gt_max_orthonormality_error": float(f"{self.max_rotation_error:.3g}"),
        }

    def mask(self, frame: Frame, k: int, gt: GTInstance | None = None) -> np.ndarray:
        """Visible mask (H, W) bool of the ``k``-th instance of ``gt(frame)``.

        Reads the label image (GraspNet, YCB-V) or the instance mask (BOP ``mask_visib``).
        Pass ``gt`` (that instance) to avoid re-reading the frame's GT.
        """
        from u6d_bench.datasets.images import read_mask

        g = gt if gt is not None else self.gt(frame)[k]
        return read_mask(frame, obj_id=g.obj_id)

    def _select_scenes(self, available: list[int], what: str) -> list[int]:
        if self._scene_filter is None:
            return available
        bad = [s for s in self._scene_filter if s not in available]
        if bad:
            raise U6DError(
                f"scenes {bad} are not in {what} (available: {_ranges(available)})",
                hint="choose scenes of that split, or check that they were extracted.",
            )
        return self._scene_filter

    def _unknown_object(self, obj_id: int, path: Path) -> U6DError:
        return U6DError(
            f"GT lists object {obj_id}, which has no model in this dataset",
            path=path,
            obj=obj_id,
            hint="add the object's model to the dataset's models folder (or restrict the "
            "build with --objects).",
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, split={self.split!r}, " + (
            f"camera={self.camera!r})"
        )


def _ranges(ids: list[int]) -> str:
    """[1, 2, 3, 7] -> '1-3, 7'."""
    out, ids = [], sorted(ids)
    i = 0
    while i < len(ids):
        j = i
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        out.append(str(ids[i]) if i == j else f"{ids[i]}-{ids[j]}")
        i = j + 1
    return ", ".join(out) if out else "none"


def parse_ranges(text: str) -> list[int]:
    """'160-162,170' -> [160, 161, 162, 170] (for the CLI's --scenes / --objects)."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part[1:]:
                k = part.index("-", 1)
                a, b = int(part[:k]), int(part[k + 1 :])
                if b < a:
                    raise ValueError
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise U6DError(
                f"cannot read {part!r} as an id or a range",
                hint="write ids and ranges like 160-165,170.",
            ) from None
    return out


# ---------------------------------------------------------------------- old import paths
#: picking a loader by kind lives in :mod:`u6d_bench.datasets.registry`, which imports this
#: module; re-exported lazily so that this module never imports the loaders back
_REGISTRY_NAMES = ("dataset_kinds", "open_dataset", "dataset_for_bundle")


def __getattr__(name: str):
    if name in _REGISTRY_NAMES:
        from u6d_bench.datasets import registry

        return getattr(registry, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
