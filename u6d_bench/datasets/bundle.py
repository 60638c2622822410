"""The benchmark bundle (``.u6d``): everything scoring needs for one split, in one file.

A bundle is a zip archive with fixed member order, fixed timestamps and fixed
permissions, so that building the same split twice gives identical bytes:

``manifest.json``
    format, format_version, source (dataset kind), split (the name the bundle registers
    under), source_split, camera, counts, ``members``: the sha256 of every member but the
    two manifests, and the loader's description of what it read (model frame, scenes...).
    Its sha256 is the bundle's **id** (:attr:`Bundle.sha256`, named by ``scores.json``
    and the leaderboard): it covers the content only, so the same tree built from any
    folder into any file name has the same id.
``provenance.json``
    how and where it was built: command, source_root, package_version, spec_sources
    (:data:`~u6d_bench.records.PROVENANCE_KEYS`). Not covered by the id nor listed in
    ``members`` (zip's CRC-32 still catches a damaged copy); ``manifest.json`` names it
    (``provenance_member``).
``objects.json``
    per object: obj_id, name, units of the source mesh, mesh (path relative to the
    dataset root), diameter_m, box_diagonal_m, points (member name), n_points,
    spec_source and the SymmetrySpec's own arrays (exact: JSON floats round-trip).
``points/<obj_id>.npy``
    (N, 3) float64 evaluation points in the model frame, metres.
``gt/<column>.npy``, ``images/<column>.npy``
    the columns of :class:`~u6d_bench.records.GTTable` and
    :class:`~u6d_bench.records.ImageTable` (metres, model -> camera; GT rotations
    re-orthonormalised where the source's were off).
``bop/...`` (format 2, bundles built from BOP trees)
    what the BOP toolkit reads, raw, for ``--bop19`` / ``--bop24``
    (:mod:`u6d_bench.datasets.bop_tables`): every GT instance of the evaluated images with
    its rotation as stored and its visib_fract, the target lists, the raw
    ``models_info.json`` entries and the model vertices (mm).

Format 1 bundles (no ``bop/`` members) still load; the BOP modes refuse them with the
command that rebuilds them.
``coco/...`` (BOP trees with masks; ``u6d-bench build --no-masks`` leaves it out)
    the 2D ground truth of ``u6d-eval --coco`` (:mod:`u6d_bench.datasets.masks`): visible
    masks as COCO counts, modal and amodal boxes, ignore flags; read lazily.
``vsd/...`` (optional, ``u6d-bench build --with-depth``)
    depth images and meshes for VSD (:mod:`u6d_bench.datasets.depth_store`); the depth
    images are read and checksum-verified lazily, when VSD asks for them.

Bundles written before ``provenance.json`` existed (one manifest holding the command
and the folder) still load; their id stays what it was, the sha256 of the file.

This module reads a bundle (:func:`load_bundle`). Writing it and the members' encoding are
:mod:`u6d_bench.datasets.bundle_format`; opening it and checking every member against the
manifest, :mod:`u6d_bench.datasets.bundle_verify` (both re-exported here).
:class:`~u6d_bench.records.Bundle` and :class:`~u6d_bench.records.Manifest` live in
:mod:`u6d_bench.records` (re-exported here); the local registry of bundles (``--split``)
is :mod:`u6d_bench.datasets.store` (its functions are re-exported here too).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

# The format (members, encoding, writing) and the verification live in their own modules;
# their names stay importable from here, where users and the rest of the package find them.
from u6d_bench.datasets.bundle_format import (  # noqa: F401
    _GT_COLUMNS,
    _IMAGE_COLUMNS,
    FORMAT,
    FORMAT_VERSION,
    MANIFEST,
    OBJECTS,
    PROVENANCE,
    SUFFIX,
    _check_name,
    _spec_from_doc,
    bundle_members,
    write_bundle,
)
from u6d_bench.datasets.bundle_verify import (  # noqa: F401
    _open_zip,
    _verify,
    bundle_id,
    inspect_bundle,
    verify_bundle,
)
from u6d_bench.errors import U6DError
from u6d_bench.files import sha256_file  # noqa: F401  (sha256_file: old path too)
from u6d_bench.records import Bundle, GTTable, ImageTable, Manifest, ObjectModel  # noqa: F401


def _load_npy(blob: bytes, name: str, path: Path) -> np.ndarray:
    try:
        return np.lib.format.read_array(io.BytesIO(blob), allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise U6DError(f"bundle member {name} is not a valid .npy ({e})", path=path) from None


def load_bundle(path: str | Path) -> Bundle:
    """Read and verify a bundle.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Bundle

    Raises
    ------
    U6DError
        Missing file, not a bundle, a newer format, or any checksum mismatch.
    """
    path = Path(path)
    with _open_zip(path) as zf:
        man, data, content_id = _verify(zf, path, lazy=True)
    try:
        odoc = json.loads(data[OBJECTS].decode("utf-8"))["objects"]
    except (KeyError, UnicodeDecodeError, json.JSONDecodeError, TypeError) as e:
        raise U6DError(f"{OBJECTS} is malformed ({e})", path=path) from None
    root = man.source_root
    objects: dict[int, ObjectModel] = {}
    for d in odoc:
        try:
            oid = int(d["obj_id"])
            pts = _load_npy(data[d["points"]], d["points"], path)
            mesh = d.get("mesh")
            mesh_path = None
            if mesh is not None:
                mesh_path = Path(mesh)
                if root and not mesh_path.is_absolute():
                    mesh_path = Path(root) / mesh_path
            objects[oid] = ObjectModel(
                obj_id=oid,
                name=str(d.get("name", "")),
                mesh_path=mesh_path,
                units=str(d.get("units", "m")),
                spec=_spec_from_doc(d["symmetry"], path, oid),
                points=pts,
                diameter_m=float(d["diameter_m"]),
                box_diagonal_m=float(d["box_diagonal_m"]),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise U6DError(f"{OBJECTS}: malformed object entry ({e})", path=path) from None

    def col(prefix, name):
        member = f"{prefix}/{name}.npy"
        if member not in data:
            raise U6DError(f"bundle member {member} is missing", path=path, hint="rebuild it.")
        return _load_npy(data[member], member, path)

    gt = GTTable(**{c: col("gt", c) for c in _GT_COLUMNS})
    images = ImageTable(**{c: col("images", c) for c in _IMAGE_COLUMNS})
    from u6d_bench.datasets.bop_tables import tables_from_members

    return Bundle(
        manifest=man,
        objects=objects,
        gt=gt,
        images=images,
        path=path,
        sha256=content_id or sha256_file(path),
        bop=tables_from_members(data, path),
    )


# ---------------------------------------------------------------------- old import paths
#: the local registry moved to :mod:`u6d_bench.datasets.store`; imported lazily because
#: store itself reads bundles through this module
_STORE_NAMES = ("default_data_dir", "list_bundles", "register_bundle", "find_bundle",
                "_bundles_dir")


def __getattr__(name: str):
    if name in _STORE_NAMES:
        from u6d_bench.datasets import store

        return getattr(store, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
