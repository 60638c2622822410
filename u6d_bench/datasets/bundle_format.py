"""The bundle's file format: what each member holds and how it is encoded (deterministic
bytes: sorted JSON, ``.npy`` v1.0, fixed zip metadata), and writing a bundle.

The members are described in :mod:`u6d_bench.datasets.bundle`; reading them back and
checking them against the manifest is :mod:`u6d_bench.datasets.bundle_verify`.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.files import atomic_writer, require_dir
from u6d_bench.records import PROVENANCE_KEYS, GTTable, ImageTable, ObjectModel
from u6d_bench.symmetry.spec import SymmetrySpec

FORMAT = "u6d-bundle"
FORMAT_VERSION = 2
SUFFIX = ".u6d"
MANIFEST = "manifest.json"
PROVENANCE = "provenance.json"
OBJECTS = "objects.json"
#: zip members get this timestamp (the earliest zip can store) so bytes never depend on time.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
_GT_COLUMNS = ("scene_id", "im_id", "obj_id", "R", "t_m", "visib_fract")
_IMAGE_COLUMNS = ("scene_id", "im_id", "K", "width", "height")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


def _sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), version=(1, 0), allow_pickle=False)
    return buf.getvalue()


def _json_bytes(doc) -> bytes:
    # sort_keys + fixed separators: the same content always gives the same bytes; Python's
    # float repr round-trips float64 exactly.
    return (json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n").encode("utf-8")


def _floats(a) -> list | None:
    if a is None:
        return None
    return np.asarray(a, dtype=np.float64).tolist()


def _spec_to_doc(spec: SymmetrySpec) -> dict:
    return {
        "case": spec.case,
        "group": spec.group_name,
        "R": _floats(spec.R),
        "t_m": _floats(spec.t),
        "axis": _floats(spec.axis),
        "axis_point_m": _floats(spec.axis_point),
        "sphere_center_m": _floats(spec.sphere_center),
    }


def _spec_from_doc(doc: dict, where, obj) -> SymmetrySpec:
    try:
        R = np.asarray(doc["R"], dtype=np.float64).reshape(-1, 3, 3)
        t = np.asarray(doc["t_m"], dtype=np.float64).reshape(-1, 3)

        def vec(key):
            v = doc.get(key)
            return None if v is None else np.asarray(v, dtype=np.float64).reshape(3)

        spec = SymmetrySpec(
            R=R,
            t=t,
            axis=vec("axis"),
            axis_point=vec("axis_point_m"),
            sphere_center=vec("sphere_center_m"),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise U6DError(
            f"objects.json: symmetry of object {obj} is malformed ({e})",
            path=where,
            hint="rebuild the bundle with u6d-bench build.",
        ) from None
    if len(R) != len(t) or len(R) == 0:
        raise U6DError(f"objects.json: symmetry of object {obj} is malformed", path=where)
    return spec


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise U6DError(
            f"bundle split name {name!r} is not a plain name",
            hint="use letters, digits, '-', '_', '.' or '+' (e.g. novel, lmo-test).",
        )
    return name


# ---------------------------------------------------------------------- write
def _validate_tables(objects: dict[int, ObjectModel], gt: GTTable, images: ImageTable):
    if not objects:
        raise U6DError("a bundle needs at least one object")
    for oid, o in objects.items():
        if int(oid) != int(o.obj_id):
            raise U6DError(f"objects key {oid} != its obj_id {o.obj_id}", obj=oid)
        p = None if o.points is None else np.asarray(o.points, dtype=np.float64)
        if p is None or p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            raise U6DError(
                "object has no evaluation points (an (N, 3) array in metres)",
                obj=oid,
                hint="build the bundle with build_bundle, which samples them from the mesh.",
            )
        if not np.isfinite(p).all():
            raise U6DError("evaluation points contain NaN or inf", obj=oid)
        for name in ("diameter_m", "box_diagonal_m"):
            v = float(getattr(o, name))
            if not np.isfinite(v) or v <= 0:
                raise U6DError(f"{name} must be a positive number, got {v}", obj=oid)
    G = len(gt)
    for col in _GT_COLUMNS:
        a = np.asarray(getattr(gt, col))
        want = (G, 3, 3) if col == "R" else (G, 3) if col == "t_m" else (G,)
        if a.shape != want:
            raise U6DError(f"GT column {col} has shape {a.shape}, expected {want}")
    I = len(images)
    for col in _IMAGE_COLUMNS:
        a = np.asarray(getattr(images, col))
        want = (I, 3, 3) if col == "K" else (I,)
        if a.shape != want:
            raise U6DError(f"image column {col} has shape {a.shape}, expected {want}")
    if not (np.isfinite(gt.R).all() and np.isfinite(gt.t_m).all()):
        bad = np.flatnonzero(~(np.isfinite(gt.R).all(axis=(1, 2)) & np.isfinite(gt.t_m).all(1)))
        i = int(bad[0])
        raise U6DError(
            f"GT pose of scene {gt.scene_id[i]} image {gt.im_id[i]} contains NaN or inf",
            obj=int(gt.obj_id[i]),
        )
    if not np.isfinite(images.K).all():
        raise U6DError("camera intrinsics contain NaN or inf")
    unknown = sorted(set(np.unique(gt.obj_id).tolist()) - {int(k) for k in objects})
    if unknown:
        raise U6DError(
            f"GT references object ids {unknown} that have no model",
            hint="add their meshes to the dataset's models, or drop them from the split.",
        )
    img = set(zip(images.scene_id.tolist(), images.im_id.tolist()))
    if len(img) != I:
        raise U6DError("the images table lists an image twice")
    missing = set(zip(gt.scene_id.tolist(), gt.im_id.tolist())) - img
    if missing:
        s, i = min(missing)
        raise U6DError(f"GT of scene {s} image {i} has no entry in the images table")


def _sorted_tables(gt: GTTable, images: ImageTable) -> tuple[GTTable, ImageTable]:
    og = np.lexsort((np.asarray(gt.obj_id), np.asarray(gt.im_id), np.asarray(gt.scene_id)))
    gt = GTTable(
        scene_id=np.asarray(gt.scene_id, dtype=np.int64)[og],
        im_id=np.asarray(gt.im_id, dtype=np.int64)[og],
        obj_id=np.asarray(gt.obj_id, dtype=np.int64)[og],
        R=np.asarray(gt.R, dtype=np.float64)[og],
        t_m=np.asarray(gt.t_m, dtype=np.float64)[og],
        visib_fract=np.asarray(gt.visib_fract, dtype=np.float64)[og],
    )
    oi = np.lexsort((np.asarray(images.im_id), np.asarray(images.scene_id)))
    images = ImageTable(
        scene_id=np.asarray(images.scene_id, dtype=np.int64)[oi],
        im_id=np.asarray(images.im_id, dtype=np.int64)[oi],
        K=np.asarray(images.K, dtype=np.float64)[oi],
        width=np.asarray(images.width, dtype=np.int64)[oi],
        height=np.asarray(images.height, dtype=np.int64)[oi],
    )
    return gt, images


def bundle_members(
    *, objects: dict[int, ObjectModel], gt: GTTable, images: ImageTable, manifest: dict,
    bop=None,
    extra_members: dict[str, bytes] | None = None,
    provenance: dict | None = None,
) -> dict[str, bytes]:
    """The bundle's members as bytes, the two manifests last (one holds the others' sha256).

    ``extra_members``: further members (e.g. the ``vsd/`` depth members), listed in the
    manifest's checksums like the others. The :data:`~u6d_bench.records.PROVENANCE_KEYS`
    of ``manifest`` and the fields of ``provenance`` go to ``provenance.json``, outside
    the bundle's id; everything else of ``manifest`` is content."""
    from u6d_bench import __version__

    _validate_tables(objects, gt, images)
    gt, images = _sorted_tables(gt, images)
    members: dict[str, bytes] = {}
    obj_docs = []
    for oid in sorted(int(k) for k in objects):
        o = objects[oid]
        pname = f"points/{oid:06d}.npy"
        members[pname] = _npy_bytes(np.asarray(o.points, dtype=np.float64))
        mesh = o.mesh_path
        obj_docs.append(
            {
                "obj_id": oid,
                "name": str(o.name),
                "units": str(o.units),
                "mesh": None if mesh is None else Path(mesh).as_posix(),
                "diameter_m": float(o.diameter_m),
                "box_diagonal_m": float(o.box_diagonal_m),
                "points": pname,
                "n_points": int(len(o.points)),
                "symmetry": _spec_to_doc(o.spec),
            }
        )
    members[OBJECTS] = _json_bytes({"objects": obj_docs})
    for col in _GT_COLUMNS:
        members[f"gt/{col}.npy"] = _npy_bytes(getattr(gt, col))
    for col in _IMAGE_COLUMNS:
        members[f"images/{col}.npy"] = _npy_bytes(getattr(images, col))
    if bop is not None:
        from u6d_bench.datasets.bop_tables import tables_to_members

        members.update(tables_to_members(bop))
    for name, blob in (extra_members or {}).items():
        if name in members or name in (MANIFEST, PROVENANCE):
            raise U6DError(f"extra bundle member {name} clashes with a standard member")
        members[name] = blob
    man = {k: v for k, v in manifest.items() if k not in PROVENANCE_KEYS}
    prov = {k: manifest[k] for k in PROVENANCE_KEYS if k in manifest}
    prov.update(provenance or {})
    prov.setdefault("command", "")
    prov["package_version"] = __version__
    man.setdefault("source", "")
    man.setdefault("camera", "")
    man["split"] = _check_name(str(man.get("split", "")))
    man["format"] = FORMAT
    man["format_version"] = FORMAT_VERSION
    man["provenance_member"] = PROVENANCE
    man["counts"] = {
        "objects": len(objects),
        "images": len(images),
        "scenes": int(len(np.unique(images.scene_id))),
        "gt_instances": len(gt),
    }
    man["members"] = {name: _sha256_bytes(data) for name, data in sorted(members.items())}
    try:
        members[MANIFEST] = _json_bytes(man)
        members[PROVENANCE] = _json_bytes(prov)
    except (TypeError, ValueError) as e:
        raise U6DError(f"manifest is not JSON-serialisable: {e}") from None
    return members


def write_bundle(
    path: str | Path,
    *,
    objects: dict[int, ObjectModel],
    gt: GTTable,
    images: ImageTable,
    manifest: dict,
    extra_members: dict[str, bytes] | None = None,
    bop=None,
    provenance: dict | None = None,
) -> Path:
    """Write a bundle atomically (temporary file + rename) with deterministic bytes.

    Parameters
    ----------
    path : str or Path
        Output file (``.u6d`` by convention); replaced only once the new one is complete.
    objects : dict[int, ObjectModel]
        Each with ``points`` (N, 3) m, positive ``diameter_m`` and ``box_diagonal_m``.
    gt : GTTable
        Metres, model -> camera; every obj_id must be in ``objects``.
    images : ImageTable
        Every image of the split; every GT image must be listed.
    manifest : dict
        At least ``split`` (a plain name); usually ``source``, ``source_split``,
        ``camera``, ``command``, ``source_root``. The format fields, counts and member
        checksums are added; the provenance fields (``command``, ``source_root``,
        ``spec_sources``, the package version) go to ``provenance.json``.
    extra_members : dict[str, bytes], optional
        Further content members (the ``vsd/`` depth members).
    bop : BopTables, optional
        The raw BOP inputs (:func:`~u6d_bench.datasets.bop_tables.read_bop_tables`),
        stored under ``bop/`` for the BOP modes.
    provenance : dict, optional
        Further provenance fields (not covered by the bundle's id).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    members = bundle_members(objects=objects, gt=gt, images=images, manifest=manifest, bop=bop,
                             extra_members=extra_members, provenance=provenance)
    order = [MANIFEST, PROVENANCE, *sorted(n for n in members if n not in (MANIFEST, PROVENANCE))]
    parent = require_dir(path.parent, hint="create it or choose another -o.")
    started = False  # past creating the temporary file: an OSError is then the write's
    try:
        with atomic_writer(path, perm=0o644) as f:
            started = True
            with zipfile.ZipFile(f, "w") as zf:
                for name in order:
                    info = zipfile.ZipInfo(name, date_time=_ZIP_EPOCH)
                    info.compress_type = zipfile.ZIP_DEFLATED
                    info.external_attr = 0o644 << 16
                    info.create_system = 3  # unix, whatever the host
                    zf.writestr(info, members[name], compresslevel=6)
    except OSError as e:
        if not started:
            raise U6DError(
                f"cannot write in the output folder ({e.strerror})",
                path=parent,
                hint="choose a writable folder with -o.",
            ) from None
        raise U6DError(f"cannot write bundle: {e.strerror or e}", path=path) from None
    return path
