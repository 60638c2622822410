"""Batch mode: annotate every mesh in a folder or a BOP ``models/`` directory.

What is an object (:func:`discover`):

- **BOP models folder**: the folder holds ``obj_NNNNNN.<mesh>`` files. Each is one object
  (id from the name); its ``models_info.json`` is read and written back with the symmetry
  fields filled in. Other meshes beside them and subfolders (e.g. ``models_eval/`` copies)
  are skipped, each with its reason.
- **Anything else**: one object per mesh file, found recursively (sorted by relative
  path), with one exception: a folder holding one of the conventional per-object mesh
  names (:data:`PREFERRED`: YCB-Video ``002_master_chef_can/textured.obj``, GraspNet
  ``000/nontextured.ply``) is one object, named after the folder; its other meshes are
  alternative versions of it and are skipped with that reason. Ids: the names' numbers
  when every object's name is a number (GraspNet), else 1, 2, ... in sorted order (the
  YCB-Video convention).

Hidden files and folders are ignored; non-mesh files (textures, ``.mtl``) are counted
as skipped.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from u6d_bench.errors import U6DError

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".glb", ".gltf", ".off")
#: A folder holding one of these is one object; the first of them present is its mesh.
PREFERRED = ("textured.obj", "nontextured.ply", "textured.ply", "model.ply", "points.ply")
_BOP = re.compile(r"^obj_(\d+)$")
#: files that are never reported as skipped
_QUIET = {"models_info.json"}


#: File stems that name a kind of file, not the object (YCB's textured.obj, GraspNet's
#: nontextured.ply, Google Scanned Objects' model.obj, ...): the folder names the object.
GENERIC_STEMS = frozenset({
    "textured", "nontextured", "textured_simple", "model", "models", "mesh", "meshes",
    "google_16k", "google_64k", "google_512k", "poisson", "tsdf", "object", "obj", "scan",
    "untitled", "model_normalized", "visual", "collision",
})


def object_name(path: Path) -> str:
    """The spec's object name in single-file mode: the file stem, or the folder's name
    where the stem is a generic one (``textured`` for every YCB mesh); a folder named
    like the layout (``google_16k``) is passed over for its parent."""
    stem = path.stem
    if stem.lower() not in GENERIC_STEMS:
        return stem
    for parent in path.resolve().parents:
        if parent.name and parent.name.lower() not in GENERIC_STEMS:
            return parent.name
    return stem



@dataclass(frozen=True)
class Item:
    """One object of a batch: id, name, mesh path."""

    obj_id: int
    name: str
    path: Path

    @property
    def stem(self) -> str:
        return f"{self.obj_id:02d}_{_safe(self.name)}"


@dataclass(frozen=True)
class Discovery:
    """What :func:`discover` found.

    Attributes
    ----------
    items : list of Item
        The objects, in id order.
    skipped : list of (Path, str)
        Mesh files and folders not annotated, each with the reason.
    other_files : int
        Non-mesh files ignored (textures, materials, notes).
    layout : str
        ``"bop"`` or ``"meshes"``.
    models_dir : Path or None
        The BOP models folder (where ``models_info.json`` is read), None otherwise.
    """

    items: list[Item]
    skipped: list[tuple[Path, str]] = field(default_factory=list)
    other_files: int = 0
    layout: str = "meshes"
    models_dir: Path | None = None


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "object"


def _is_mesh(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in MESH_SUFFIXES


def _visible(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if not p.name.startswith("."))


def _bop(folder: Path, entries: list[Path], names: dict[int, str]) -> Discovery:
    items: list[Item] = []
    skipped: list[tuple[Path, str]] = []
    other = 0
    for p in entries:
        m = _BOP.match(p.stem)
        if _is_mesh(p) and m:
            i = int(m.group(1))
            if any(it.obj_id == i for it in items):
                skipped.append((p, f"a second mesh of object {i} (the first is used)"))
                continue
            items.append(Item(i, names.get(i, p.stem), p))
        elif _is_mesh(p):
            skipped.append((p, "not named obj_NNNNNN in a BOP models folder"))
        elif p.is_dir():
            skipped.append(
                (p, "subfolder of a BOP models folder (not read; annotate it on its own)")
            )
        elif p.name not in _QUIET:
            other += 1
    return Discovery(sorted(items, key=lambda it: it.obj_id), skipped, other, "bop", folder)


def _walk(folder: Path, root: Path, found: list, skipped: list, other: list) -> None:
    """Collect (name, mesh) objects under ``folder`` (see the module docstring)."""
    if folder != root and _is_bop(folder):
        skipped.append((folder, "a BOP models folder: annotate it on its own"))
        return
    entries = _visible(folder)
    meshes = [p for p in entries if _is_mesh(p)]
    pick = next((folder / n for n in PREFERRED if (folder / n).is_file()), None)
    if pick is not None and folder != root:
        found.append((folder.name, pick, folder.relative_to(root)))
        for p in meshes:
            if p != pick:
                skipped.append(
                    (p, f"another version of object {folder.name!r} ({pick.name} is used)")
                )
    else:
        for p in meshes:
            found.append((p.stem, p, p.relative_to(root)))
    other.append(sum(1 for p in entries if p.is_file() and not _is_mesh(p)))
    for d in entries:
        if d.is_dir():
            _walk(d, root, found, skipped, other)


def _is_bop(folder: Path) -> bool:
    return folder.is_dir() and any(_is_mesh(p) and _BOP.match(p.stem) for p in folder.iterdir())


def discover(folder, names: dict[int, str] | None = None) -> Discovery:
    """Find the objects of a batch folder (see the module docstring).

    Parameters
    ----------
    folder : path
        A BOP models folder, a BOP dataset root (its ``models/`` is used), or any folder
        of meshes (searched recursively).
    names : {obj_id: name}, optional
        Overrides the names found (e.g. LM-O's ``10: eggbox``).

    Returns
    -------
    Discovery
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise U6DError("batch input is not a folder", path=folder)
    names = names or {}
    if _is_bop(folder):
        return _bop(folder, _visible(folder), names)
    if _is_bop(folder / "models"):
        inner = _bop(folder / "models", _visible(folder / "models"), names)
        rest = [
            (p, "outside the BOP models/ folder")
            for p in _visible(folder)
            if p.name != "models" and (p.is_dir() or _is_mesh(p))
        ]
        return Discovery(
            inner.items, rest + inner.skipped, inner.other_files, "bop", folder / "models"
        )
    found: list = []
    skipped: list = []
    other: list = []
    _walk(folder, folder, found, skipped, other)
    if not found:
        raise U6DError(
            "no mesh files found (searched recursively)",
            path=folder,
            hint=f"put meshes ({', '.join(MESH_SUFFIXES)}) in the folder or its subfolders.",
        )
    found.sort(key=lambda f: f[2].as_posix())
    numeric = all(name.isdigit() for name, _, _ in found)
    ids = [int(n) for n, _, _ in found] if numeric else list(range(1, len(found) + 1))
    if numeric and len(set(ids)) < len(ids):
        ids = list(range(1, len(found) + 1))
    items = [Item(i, names.get(i, name), p) for i, (name, p, _) in zip(ids, found)]
    return Discovery(sorted(items, key=lambda it: it.obj_id), skipped, sum(other), "meshes")


def read_names(path) -> dict[int, str]:
    """An id -> name map from a YAML or JSON file (``{10: eggbox, 11: glue}``)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise U6DError("names file not found", path=path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        raise U6DError(f"not valid YAML/JSON: {e}", path=path) from None
    if not isinstance(doc, dict):
        raise U6DError("names file must map object ids to names", path=path)
    try:
        return {int(k): str(v) for k, v in doc.items()}
    except (TypeError, ValueError):
        raise U6DError("names file keys must be integer object ids", path=path) from None


def read_models_info(folder) -> dict:
    """``models_info.json`` of a BOP models folder, or {} when there is none."""
    p = Path(folder) / "models_info.json"
    if not p.is_file():
        return {}
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise U6DError(f"not valid JSON: {e.msg}", path=p, line=e.lineno) from None
    if not isinstance(doc, dict):
        raise U6DError("models_info.json must be an object keyed by object id", path=p)
    return doc


def label_disagreement(entry: dict | None, found) -> str | None:
    """How an input ``models_info.json`` entry's symmetry label differs from ``found``.

    Parameters
    ----------
    entry : dict or None
        The input entry (mm). An entry without symmetry fields says "no symmetry" (C1), as
        in BOP; None (no entry at all) says nothing.
    found : SymmetrySpec
        The spec the annotation writes.

    Returns
    -------
    str or None
        A sentence naming both labels, or None when they agree.
    """
    import numpy as np

    from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

    if entry is None:
        return None
    try:
        given = SymmetrySpec.from_bop(entry)
    except U6DError as e:
        return f"its input label cannot be read ({e.message})"
    fields = [k for k in ("symmetries_continuous", "symmetries_discrete") if entry.get(k)]
    said = f"{given.group_name} ({', '.join(fields)})" if fields else "C1 (no symmetry fields)"
    if given.group_name != found.group_name:
        return f"models_info.json says {said}, the annotation found {found.group_name}"
    if given.case == SymmetryCase.AXIS:
        assert given.axis is not None and found.axis is not None  # both case 3 (same group)
        angle = np.degrees(np.arccos(min(1.0, abs(float(np.dot(given.axis, found.axis))))))
        if angle > 5.0:
            return (
                f"models_info.json's continuous axis {np.round(given.axis, 3).tolist()} is "
                f"{angle:.0f} deg from the one found {np.round(found.axis, 3).tolist()}"
            )
    return None
