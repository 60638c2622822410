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

:class:`~u6d_bench.records.Bundle` and :class:`~u6d_bench.records.Manifest` live in
:mod:`u6d_bench.records` (re-exported here); the local registry of bundles (``--split``)
is :mod:`u6d_bench.datasets.store` (its functions are re-exported here too).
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
from u6d_bench.files import atomic_writer, require_dir, sha256_file  # sha256_file: old path too
from u6d_bench.records import PROVENANCE_KEYS, Bundle, GTTable, ImageTable, Manifest, ObjectModel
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


# ---------------------------------------------------------------------- helpers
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


# ---------------------------------------------------------------------- read
def _open_zip(path: Path) -> zipfile.ZipFile:
    if not path.exists():
        raise U6DError(
            "bundle file not found",
            path=path,
            hint="check the path, or build one with `u6d-bench build`.",
        )
    if path.is_dir():
        raise U6DError("is a folder, not a bundle file", path=path)
    try:
        return zipfile.ZipFile(path, "r")
    except (zipfile.BadZipFile, OSError) as e:
        raise U6DError(
            f"not a u6d bundle ({e})",
            path=path,
            hint="the file is truncated or not a bundle: rebuild it with `u6d-bench build`.",
        ) from None


def _read_member(zf: zipfile.ZipFile, name: str, path: Path) -> bytes:
    try:
        return zf.read(name)
    except KeyError:
        raise U6DError(
            f"bundle member {name} is missing",
            path=path,
            hint="the bundle is damaged: rebuild it with `u6d-bench build`.",
        ) from None
    except (zipfile.BadZipFile, OSError, EOFError) as e:  # CRC errors, truncation
        raise U6DError(
            f"bundle member {name} cannot be read ({e})",
            path=path,
            hint="the bundle is damaged: rebuild it or copy it again.",
        ) from None


#: Members read (and verified) only when used: the depth images VSD needs, the 2D ground
#: truth ``u6d-eval --coco`` needs (:mod:`u6d_bench.datasets.masks`).
_LAZY_PREFIX = ("vsd/depth/", "coco/")


def _verify(zf: zipfile.ZipFile, path: Path, *, lazy: bool = False
            ) -> tuple[Manifest, dict[str, bytes], str]:
    """(manifest, the members read, the content id: "" for a bundle written before
    ``provenance.json``, whose id is the file's sha256)."""
    raw = _read_member(zf, MANIFEST, path)
    try:
        man = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise U6DError(
            f"{MANIFEST} is not valid JSON ({e})", path=path, hint="rebuild the bundle."
        ) from None
    if not isinstance(man, dict) or man.get("format") != FORMAT:
        raise U6DError(
            f"not a u6d bundle ({MANIFEST} lacks format: {FORMAT})",
            path=path,
            hint="build bundles with `u6d-bench build`.",
        )
    version = man.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise U6DError(
            f"bundle format_version {version!r} is newer than this u6d-bench reads "
            f"({FORMAT_VERSION})",
            path=path,
            hint="upgrade u6d-bench (pip install -U u6d-bench).",
        )
    listed = man.get("members")
    if not isinstance(listed, dict):
        raise U6DError(f"{MANIFEST} has no member checksums", path=path, hint="rebuild it.")
    split_out = man.get("provenance_member") == PROVENANCE
    present = set(zf.namelist()) - {MANIFEST} - ({PROVENANCE} if split_out else set())
    extra = sorted(present - set(listed))
    if extra:
        raise U6DError(
            f"bundle holds members the manifest does not list: {extra[:5]}",
            path=path,
            hint="the bundle was modified after it was built: rebuild it with `u6d-bench build`.",
        )
    data = {}
    for name in sorted(listed):
        if lazy and name.startswith(_LAZY_PREFIX):
            if name not in present:
                raise U6DError(f"bundle member {name} is missing", path=path,
                               hint="the bundle is damaged: rebuild it with `u6d-bench build`.")
            continue
        blob = _read_member(zf, name, path)
        if _sha256_bytes(blob) != listed[name]:
            raise U6DError(
                f"checksum of bundle member {name} does not match the manifest",
                path=path,
                hint="the bundle is corrupt or was modified: rebuild it with `u6d-bench build` "
                "or copy it again.",
            )
        data[name] = blob
    prov: dict = {}
    if split_out:
        # not in the checksums (it is outside the id); zip's CRC-32 still catches damage
        blob = _read_member(zf, PROVENANCE, path)
        try:
            prov = json.loads(blob.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise U6DError(f"{PROVENANCE} is not valid JSON ({e})", path=path,
                           hint="rebuild the bundle.") from None
        if not isinstance(prov, dict):
            raise U6DError(f"{PROVENANCE} is not a JSON object", path=path,
                           hint="rebuild the bundle.")
    return Manifest.from_dict(man, prov), data, _sha256_bytes(raw) if split_out else ""


def verify_bundle(path: str | Path) -> dict:
    """Check a bundle's format and every member's sha256; return its manifest.

    Returns
    -------
    dict
        The manifest's content and provenance fields together (the old single manifest's
        shape).

    Raises
    ------
    U6DError
        Naming the file and the first member that fails.
    """
    return inspect_bundle(path)[0].to_dict()


def inspect_bundle(path: str | Path) -> tuple[Manifest, str]:
    """Verify a bundle (every member's sha256) and return its manifest and id.

    Raises
    ------
    U6DError
        As :func:`verify_bundle`.
    """
    path = Path(path)
    with _open_zip(path) as zf:
        man, _, content_id = _verify(zf, path)
    return man, content_id or sha256_file(path)


def bundle_id(path: str | Path) -> str:
    """A bundle's id (:attr:`~u6d_bench.records.Bundle.sha256`), after verifying it.

    The sha256 of its ``manifest.json``, which lists the sha256 of every content member
    and holds no provenance: the same content gives the same id whatever the folder it
    was built from and the file's name. For a bundle written before ``provenance.json``
    existed, the sha256 of the file (its id then).

    Raises
    ------
    U6DError
        As :func:`verify_bundle`.
    """
    return inspect_bundle(path)[1]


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
