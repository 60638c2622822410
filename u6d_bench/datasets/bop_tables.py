"""What the BOP toolkit reads from a dataset tree, kept raw for the BOP modes.

``u6d-eval --bop19`` / ``--bop24`` must decide exactly as the toolkit's scripts do, so
they read what the toolkit reads, unchanged (see ``docs/evaluation.md``):

- every GT instance of the evaluated images (all objects, ``scene_gt.json`` order, the
  rotation matrices as stored: never re-orthonormalised, translations in mm) with its
  ``visib_fract`` from ``scene_gt_info.json``;
- the targets: ``test_targets_bop19.json`` (scene, image, object, inst_count; file order)
  and ``test_targets_bop24.json`` (scene, image; file order) where the tree has them,
  else every GT instance / every image;
- per object the raw ``models_info.json`` entry (diameter, symmetries: the dataset's own,
  never a project spec) and the model's vertices as the toolkit's ``inout.load_ply``
  reads them (ASCII values parsed as float64, binary floats widened), both from
  ``models_eval/`` where the tree has it (the toolkit evaluates with those), else
  ``models/``;
- per image K and the image width.

The bundle stores these under ``bop/`` (:mod:`u6d_bench.datasets.bundle`).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from u6d_bench.datasets._io import png_size, read_json
from u6d_bench.errors import U6DError

TARGETS19 = "test_targets_bop19.json"
TARGETS24 = "test_targets_bop24.json"
PREFIX = "bop/"
EVAL_MODELS = "models_eval"
_GT = ("scene_id", "im_id", "obj_id", "gt_id", "R", "t_mm", "visib_fract")
_IM = ("scene_id", "im_id", "K", "width")
_T19 = ("scene_id", "im_id", "obj_id", "inst_count")
_T24 = ("scene_id", "im_id")


@dataclass(frozen=True, eq=False)
class BopTables:
    """The raw inputs of the toolkit's evaluation of one split (arrays are columns).

    Attributes
    ----------
    dataset : str
        The BOP dataset name (``lmo``, ``xyzibd``, ...: some rules depend on it).
    gt : dict[str, ndarray]
        scene_id, im_id, obj_id, gt_id (index in scene_gt.json), R (G, 3, 3) raw,
        t_mm (G, 3), visib_fract (G,) (NaN where scene_gt_info.json lacks it); sorted by
        (scene_id, im_id, gt_id).
    images : dict[str, ndarray]
        scene_id, im_id, K (I, 3, 3), width (I,); sorted.
    targets19, targets24 : dict[str, ndarray]
        The target lists in file order (targets19: scene_id, im_id, obj_id, inst_count;
        targets24: scene_id, im_id).
    sources : dict[str, str]
        Where each target list came from (a file name, or how it was derived).
    models_info : dict[int, dict]
        Raw ``models_info.json`` entries, every object of the dataset.
    vertices : dict[int, ndarray]
        (N, 3) float64 model vertices, mm, of every object in ``gt`` or the targets.
    """

    dataset: str
    gt: dict
    images: dict
    targets19: dict
    targets24: dict
    sources: dict
    models_info: dict
    vertices: dict

    @property
    def obj_ids(self) -> list[int]:
        return sorted(self.models_info)


# ---------------------------------------------------------------------- PLY vertices
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
              "double": "f8", "float64": "f8"}


def read_ply_vertices(path: str | Path) -> np.ndarray:
    """The vertices of a PLY file as the BOP toolkit's ``inout.load_ply`` reads them.

    ASCII values are parsed as float64 (as its ``float(...)``); binary ``float`` values
    are widened from float32 (its ``struct.unpack('f')``). Every vertex is kept, in file
    order (no merging, no removal of unreferenced vertices).

    Returns
    -------
    (N, 3) float64
        In the file's units (mm for BOP).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise U6DError(f"cannot read model ({e.strerror})", path=path) from None
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise U6DError("not a PLY file (no 'ply' ... 'end_header' header)", path=path)
    body = raw[raw.index(b"\n", end) + 1:]
    n, props, fmt, in_vertex = 0, [], "ascii", False
    for line in raw[:end].decode("latin-1").splitlines():
        w = line.split()
        if not w:
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "element":
            in_vertex = w[1] == "vertex"
            if in_vertex:
                n = int(w[2])
        elif w[0] == "property" and in_vertex:
            if w[1] == "list":
                raise U6DError("vertex element with a list property is not supported",
                               path=path)
            props.append((w[-1], _PLY_TYPES.get(w[1], "")))
    names = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(names) or n <= 0:
        raise U6DError("PLY has no vertices with x, y, z", path=path)
    cols = [names.index(c) for c in "xyz"]
    if fmt == "ascii":
        lines = body.split(b"\n", n)[:n]
        try:
            table = np.array([ln.split() for ln in lines], dtype=object)
            v = np.array([[float(row[c]) for c in cols] for row in table], dtype=np.float64)
        except (ValueError, IndexError):
            raise U6DError("malformed vertex line in an ASCII PLY", path=path) from None
        return v.reshape(n, 3)
    if fmt not in ("binary_little_endian", "binary_big_endian") or "" in [p[1] for p in props]:
        raise U6DError(f"unsupported PLY format or property type ({fmt})", path=path)
    order = "<" if fmt == "binary_little_endian" else ">"
    dt = np.dtype([(nm, order + t) for nm, t in props])
    if len(body) < n * dt.itemsize:
        raise U6DError("PLY is truncated (fewer vertex bytes than declared)", path=path)
    rec = np.frombuffer(body, dtype=dt, count=n)
    return np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)


# ---------------------------------------------------------------------- from a tree
def _target_list(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    doc = read_json(path, "BOP test targets")
    if not isinstance(doc, list):
        raise U6DError("test targets must be a JSON list", path=path)
    rows = []
    for i, t in enumerate(doc):
        try:
            rows.append([int(t[k]) if k in t or k != "inst_count" else 1 for k in keys])
        except (KeyError, TypeError, ValueError):
            raise U6DError(f"entry {i} needs {', '.join(keys)}", path=path) from None
    a = np.array(rows, dtype=np.int64).reshape(len(rows), len(keys))
    return {k: a[:, j] for j, k in enumerate(keys)}


def read_bop_tables(ds, use_targets: bool = True) -> BopTables:
    """Read a :class:`~u6d_bench.datasets.bop.BopDataset`'s split as the toolkit does.

    Parameters
    ----------
    ds : BopDataset
    use_targets : bool
        Read the target files where the tree has them (the split must start with ``test``).
    """
    root = ds.root
    t19p, t24p = root / TARGETS19, root / TARGETS24
    test = ds.split.startswith("test") and use_targets
    t19 = _target_list(t19p, _T19) if test and t19p.is_file() else None
    t24 = _target_list(t24p, _T24) if test and t24p.is_file() else None
    listed = set()
    for t in (t19, t24):
        if t is not None:
            listed |= set(zip(t["scene_id"].tolist(), t["im_id"].tolist()))
    scenes = sorted(int(p.name) for p in ds.split_dir.iterdir()
                    if p.is_dir() and p.name.isdigit() and len(p.name) == 6)
    if ds._scene_filter is not None:
        scenes = [s for s in scenes if s in set(ds._scene_filter)]
    gt = {k: [] for k in _GT}
    im = {k: [] for k in _IM}
    for s in scenes:
        doc = ds._scene_json(s, "scene_gt.json", required=True)
        info = ds._scene_json(s, "scene_gt_info.json", required=False)
        cams = ds._scene_json(s, "scene_camera.json", required=False)
        cam, cam_path = ds._camera_file(s)
        ims = sorted(int(k) for k in doc)
        if listed:
            ims = [i for i in ims if (s, i) in listed]
        for i in ims:
            K, _ = ds._intrinsics(s, i, cams, cam, cam_path)
            width = (cam or {}).get("width")
            if width is None:
                sdir = ds.scene_dir(s)
                size = next((png_size(sdir / d / f"{i:06d}.png") for d in ("rgb", "gray", "depth")
                             if png_size(sdir / d / f"{i:06d}.png")), None)
                width = None if size is None else size[0]
            im["scene_id"].append(s)
            im["im_id"].append(i)
            im["K"].append(K)
            im["width"].append(int(width) if width is not None else -1)
            entries = doc[str(i)]
            inf = None if info is None else info.get(str(i))
            for k, e in enumerate(entries):
                vf = np.nan
                if inf is not None and k < len(inf) and isinstance(inf[k], dict):
                    vf = float(inf[k].get("visib_fract", np.nan))
                gt["scene_id"].append(s)
                gt["im_id"].append(i)
                gt["obj_id"].append(int(e["obj_id"]))
                gt["gt_id"].append(k)
                gt["R"].append(np.asarray(e["cam_R_m2c"], dtype=np.float64).reshape(3, 3))
                gt["t_mm"].append(np.asarray(e["cam_t_m2c"], dtype=np.float64).reshape(3))
                gt["visib_fract"].append(vf)
    G, I = len(gt["obj_id"]), len(im["im_id"])
    gt_a = {k: np.array(v, dtype=np.float64 if k in ("R", "t_mm", "visib_fract") else np.int64)
            for k, v in gt.items()}
    gt_a["R"] = gt_a["R"].reshape(G, 3, 3)
    gt_a["t_mm"] = gt_a["t_mm"].reshape(G, 3)
    im_a = {k: np.array(v, dtype=np.float64 if k == "K" else np.int64) for k, v in im.items()}
    im_a["K"] = im_a["K"].reshape(I, 3, 3)
    # The toolkit reads models_eval/ (its model_type "eval"): models and models_info.json.
    folder = root / EVAL_MODELS if (root / EVAL_MODELS).is_dir() else ds.models_dir
    info_path = folder / "models_info.json"
    info = read_json(info_path, "models_info.json") if info_path.is_file() else {}
    if not isinstance(info, dict):
        raise U6DError("models_info.json must be a JSON object", path=info_path)
    try:
        models_info = {int(k): dict(v) for k, v in info.items()}
    except (TypeError, ValueError):
        raise U6DError("models_info.json: keys must be object ids and entries objects",
                       path=info_path) from None
    needed = set(gt_a["obj_id"].tolist()) | set([] if t19 is None else t19["obj_id"].tolist())
    needed = sorted(needed)
    missing = [o for o in needed if "diameter" not in models_info.get(o, {})]
    if missing:
        raise U6DError(
            f"models_info.json has no diameter for objects {missing}: the BOP modes need "
            "the dataset's own entries", path=info_path,
            hint="extract the dataset's models_info.json.")
    vertices = {}
    for oid in needed:
        path = folder / f"obj_{oid:06d}.ply"
        if not path.is_file():
            raise U6DError(f"model of object {oid} not found", path=path, obj=oid,
                           hint="extract the dataset's models (the toolkit reads them here).")
        vertices[oid] = read_ply_vertices(path)
    if ds._scene_filter is not None:  # targets of the scenes asked for only
        keep = set(ds._scene_filter)
        t19, t24 = ({k: v[np.isin(t["scene_id"], list(keep))] for k, v in t.items()}
                    if t is not None else None for t in (t19, t24))
    return make_tables(ds.dataset, gt_a, im_a, models_info, vertices, t19, t24)


def make_tables(dataset: str, gt: dict, images: dict, models_info: dict, vertices: dict,
                targets19: dict | None = None, targets24: dict | None = None) -> BopTables:
    """:class:`BopTables` from columns; absent target lists are derived as the BOP modes
    do for a tree without target files (every GT instance; every image).

    Parameters
    ----------
    gt : dict
        scene_id, im_id, obj_id, gt_id, R (raw), t_mm, visib_fract columns, sorted by
        (scene_id, im_id, gt_id).
    images : dict
        scene_id, im_id, K, width columns.
    models_info : dict[int, dict]
        Raw entries, each with at least ``diameter`` (mm).
    vertices : dict[int, ndarray]
        (N, 3) mm per object.
    """
    gt = {k: np.asarray(v) for k, v in gt.items()}
    sources = {}
    if targets19 is None:
        # Every GT instance is a target: one entry per (image, object), in GT order.
        keys = np.stack([gt["scene_id"], gt["im_id"], gt["obj_id"]], 1).astype(np.int64)
        uniq, first, counts = np.unique(keys.reshape(-1, 3), axis=0, return_index=True,
                                        return_counts=True)
        order = np.argsort(first, kind="stable")
        uniq, counts = uniq.reshape(-1, 3)[order], counts[order]
        targets19 = {"scene_id": uniq[:, 0], "im_id": uniq[:, 1], "obj_id": uniq[:, 2],
                     "inst_count": counts.astype(np.int64)}
        sources["bop19"] = "every GT instance (no test_targets_bop19.json)"
    else:
        sources["bop19"] = TARGETS19
    if targets24 is None:
        targets24 = {"scene_id": np.asarray(images["scene_id"], np.int64).copy(),
                     "im_id": np.asarray(images["im_id"], np.int64).copy()}
        sources["bop24"] = "every image (no test_targets_bop24.json)"
    else:
        sources["bop24"] = TARGETS24
    return BopTables(dataset=dataset, gt=gt, images={k: np.asarray(v) for k, v in images.items()},
                     targets19=targets19, targets24=targets24, sources=sources,
                     models_info={int(k): v for k, v in models_info.items()},
                     vertices={int(k): np.asarray(v, np.float64) for k, v in vertices.items()})


# ---------------------------------------------------------------------- bundle members
def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), version=(1, 0), allow_pickle=False)
    return buf.getvalue()


def _json(doc) -> bytes:
    return (json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n").encode("utf-8")


def tables_to_members(t: BopTables) -> dict[str, bytes]:
    """``bop/...`` bundle members (deterministic bytes)."""
    out = {}
    for group, cols in (("gt", _GT), ("images", _IM), ("targets19", _T19), ("targets24", _T24)):
        table = getattr(t, group)
        for c in cols:
            out[f"{PREFIX}{group}/{c}.npy"] = _npy(table[c])
    for oid, v in t.vertices.items():
        out[f"{PREFIX}vertices/{int(oid):06d}.npy"] = _npy(np.asarray(v, dtype=np.float64))
    out[f"{PREFIX}info.json"] = _json({
        "dataset": t.dataset, "sources": t.sources,
        "models_info": {str(k): v for k, v in sorted(t.models_info.items())},
        "vertices": sorted(int(k) for k in t.vertices),
    })
    return out


def tables_from_members(data: dict[str, bytes], path) -> BopTables | None:
    """The tables back from a bundle's members (None when it has none)."""
    if f"{PREFIX}info.json" not in data:
        return None

    def npy(name):
        if name not in data:
            raise U6DError(f"bundle member {name} is missing", path=path,
                           hint="rebuild the bundle with `u6d-bench build bop ...`.")
        try:
            return np.lib.format.read_array(io.BytesIO(data[name]), allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise U6DError(f"bundle member {name} is not a valid .npy ({e})", path=path) from None

    try:
        info = json.loads(data[f"{PREFIX}info.json"].decode("utf-8"))
        groups = {g: {c: npy(f"{PREFIX}{g}/{c}.npy") for c in cols}
                  for g, cols in (("gt", _GT), ("images", _IM), ("targets19", _T19),
                                  ("targets24", _T24))}
        vertices = {int(o): npy(f"{PREFIX}vertices/{int(o):06d}.npy") for o in info["vertices"]}
        models_info = {int(k): v for k, v in info["models_info"].items()}
        return BopTables(dataset=str(info["dataset"]), sources=dict(info["sources"]),
                         models_info=models_info, vertices=vertices, **groups)
    except (KeyError, TypeError, ValueError, UnicodeDecodeError) as e:
        raise U6DError(f"bundle member {PREFIX}info.json is malformed ({e})", path=path,
                       hint="rebuild the bundle with `u6d-bench build bop ...`.") from None
