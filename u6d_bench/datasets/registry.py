"""The dataset kinds: one table, kind -> loader, read by :func:`open_dataset`,
:func:`dataset_for_bundle` and ``u6d-bench build``.

Each entry names its loader class by import path, so listing the kinds (the CLI's
choices) imports no loader, and :mod:`u6d_bench.datasets.base` (which every loader
imports) never imports the loaders back. Adding a layout is one loader module and one
entry here.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from u6d_bench.datasets.base import Dataset
from u6d_bench.errors import U6DError


def _no_options(manifest: Mapping) -> dict:
    return {}


def _bop_options(manifest: Mapping) -> dict:
    """The BOP loader's options that reopen the tree a bundle was built from."""
    kw: dict = {}
    if manifest.get("dataset"):
        kw["name"] = manifest["dataset"]
    if manifest.get("models"):
        kw["models"] = manifest["models"]
    kw["targets"] = bool(manifest.get("targets"))
    return kw


@dataclass(frozen=True)
class DatasetKind:
    """One dataset layout.

    Parameters
    ----------
    kind : str
        The name ``open_dataset`` and ``u6d-bench build`` take (``bop``).
    loader : str
        ``"module:Class"`` of its :class:`~u6d_bench.datasets.base.Dataset` subclass.
    options : tuple of str
        The loader's own keyword options (beyond ``scenes`` and ``obj_ids``).
    from_manifest : callable
        manifest -> the loader options that reopen the tree a bundle was built from.
    """

    kind: str
    loader: str
    options: tuple[str, ...] = ()
    from_manifest: Callable[[Mapping], dict] = field(default=_no_options, repr=False)

    def load(self) -> type[Dataset]:
        """The loader class (imports its module)."""
        module, name = self.loader.split(":")
        return getattr(importlib.import_module(module), name)


KINDS: dict[str, DatasetKind] = {
    k.kind: k
    for k in (
        DatasetKind("graspnet", "u6d_bench.datasets.graspnet:GraspNetDataset",
                    options=("check_annotations",)),
        DatasetKind("ycbv", "u6d_bench.datasets.ycbv:YCBVDataset"),
        DatasetKind("bop", "u6d_bench.datasets.bop:BopDataset",
                    options=("models", "targets", "name"), from_manifest=_bop_options),
        DatasetKind("synthetic", "u6d_bench.datasets.synthetic:SyntheticDataset",
                    options=("models", "targets", "name"), from_manifest=_bop_options),
    )
}


def kind_names() -> tuple[str, ...]:
    """The kinds, in the table's order (graspnet, ycbv, bop, synthetic)."""
    return tuple(KINDS)


def get_kind(kind: str) -> DatasetKind:
    """The table entry of ``kind`` (U6DError naming the known kinds if unknown)."""
    if kind not in KINDS:
        raise U6DError(
            f"unknown dataset kind {kind!r}", hint=f"use one of {', '.join(sorted(KINDS))}."
        )
    return KINDS[kind]


def dataset_kinds() -> dict[str, type[Dataset]]:
    """kind -> loader class (imports every loader)."""
    return {k: entry.load() for k, entry in KINDS.items()}


def open_dataset(
    kind: str,
    root: str | Path,
    split: str | None = None,
    camera: str | None = None,
    **options,
) -> Dataset:
    """A loader for ``root`` of the given kind (graspnet, ycbv, bop, synthetic).

    ``options`` go to the loader (``scenes``, ``obj_ids``, and the loader's own).
    """
    return get_kind(kind).load()(root, split=split, camera=camera, **options)


def dataset_for_bundle(bundle, root: str | Path | None = None, **options) -> Dataset:
    """The loader of the dataset tree a bundle was built from (to read its images).

    Parameters
    ----------
    bundle : Bundle
    root : str or Path, optional
        The dataset root on this machine (default: the manifest's ``source_root``).
    options
        Passed on to the loader (they override what the manifest says).

    Returns
    -------
    Dataset
        Same kind, split, camera and scenes as the bundle (so a bundle of a subset opens
        the same subset).
    """
    man = bundle.manifest
    root = root if root is not None else man.get("source_root")
    if not root:
        raise U6DError(
            "the bundle does not say where its dataset is",
            path=bundle.path,
            hint="give the dataset root (--data).",
        )
    entry = get_kind(man.get("source", ""))
    kw: dict = {"scenes": sorted(int(s) for s in np.unique(bundle.images.scene_id))}
    kw.update(entry.from_manifest(man))
    kw.update(options)
    return open_dataset(
        entry.kind, root, split=man.get("source_split") or None,
        camera=man.get("camera") or None, **kw,
    )
