"""Build a bundle from a dataset loader: GT, per-image K, evaluation points, specs, manifest.

Symmetry specs, first match per object:

1. ``specs=`` (a folder of ``<obj_id>_<name>.yaml``, a BOP ``models_info.json``, or a
   dict ``{obj_id: SymmetrySpec}``);
2. ``symmetry_specs/<dataset>/`` (under ``$U6D_DATA`` first, then the source checkout's
   reviewed files, then the copy a wheel installs under ``<prefix>/share/u6d-bench/``);
3. what the dataset ships (BOP ``models_info.json``: an entry without symmetry fields
   means asymmetric);
4. nothing: an error naming the objects, unless ``assume_asymmetric=True``.
"""

from __future__ import annotations

import re
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from u6d_bench.datasets.base import Dataset
from u6d_bench.datasets.bundle import load_bundle, write_bundle
from u6d_bench.datasets.store import default_data_dir
from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.geometry.mesh import box_diagonal, diameter, sample_surface
from u6d_bench.records import Bundle, GTTable, ImageTable, ObjectModel
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

_SPEC_FILE_RE = re.compile(r"^(\d+)(?:_.*)?\.ya?ml$")
#: plausible model sizes (diameter, m) and camera distances per object size
MIN_DIAMETER_M, MAX_DIAMETER_M = 0.003, 5.0
MIN_DIST_RATIO, MAX_DIST_RATIO = 0.5, 1000.0


# ---------------------------------------------------------------------- specs
def read_spec_dir(folder: str | Path) -> dict[int, tuple[SymmetrySpec, Path]]:
    """Read ``<obj_id>_<name>.yaml`` files of a folder: obj_id -> (spec, file)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise U6DError("symmetry spec folder not found", path=folder)
    out: dict[int, tuple[SymmetrySpec, Path]] = {}
    for p in sorted(folder.iterdir()):
        m = _SPEC_FILE_RE.match(p.name)
        if not m or not p.is_file():
            continue
        oid = int(m.group(1))
        if oid in out:
            raise U6DError(
                f"two spec files for object {oid}: {out[oid][1].name} and {p.name}",
                path=folder,
                obj=oid,
                hint="keep one.",
            )
        out[oid] = (SymmetrySpec.from_yaml(p, obj=oid), p)
    return out


def _read_specs_arg(specs) -> tuple[dict[int, SymmetrySpec], str]:
    if isinstance(specs, dict):
        return {int(k): v for k, v in specs.items()}, "given"
    p = Path(specs)
    if p.is_file() and p.suffix == ".json":
        from u6d_bench.datasets._io import read_json

        doc = read_json(p, "models_info.json")
        if not isinstance(doc, dict):
            raise U6DError("models_info.json must be a JSON object", path=p)
        out = {}
        for k, entry in doc.items():
            try:
                oid = int(k)
            except ValueError:
                raise U6DError(f"key {k!r} is not an object id", path=p) from None
            try:
                out[oid] = SymmetrySpec.from_bop(entry, obj=oid)
            except U6DError as e:
                raise U6DError(e.message, path=p, obj=oid, hint=e.hint) from None
        return out, str(p)
    if not p.exists():
        raise U6DError(
            "--specs path not found",
            path=p,
            hint="give a folder of <obj_id>_<name>.yaml files or a models_info.json.",
        )
    return {k: v for k, (v, _) in read_spec_dir(p).items()}, str(p)


def spec_search_dirs(dataset_name: str) -> list[Path]:
    """Where ``symmetry_specs/<dataset>/`` is looked for, in order."""
    import u6d_bench

    checkout = Path(u6d_bench.__file__).resolve().parents[1] / "symmetry_specs"
    installed = Path(sys.prefix) / "share" / "u6d-bench" / "symmetry_specs"
    return [
        default_data_dir() / "symmetry_specs" / dataset_name,
        checkout / dataset_name,
        installed / dataset_name,
    ]


def shipped_spec_sets() -> dict[str, Path]:
    """The datasets with specs under a ``symmetry_specs/`` folder: name -> folder."""
    out: dict[str, Path] = {}
    for d in spec_search_dirs("_"):
        base = d.parent
        if base.is_dir():
            for sub in sorted(base.iterdir()):
                if sub.is_dir() and not sub.name.startswith(".") and sub.name not in out:
                    out[sub.name] = sub
    return out


#: Two diameters (mm) are "the same" within this relative difference.
SAME_DIAMETER_RTOL = 5e-3


def dataset_name_notes(dataset: Dataset, *, given: bool) -> tuple[str, list[str]]:
    """What ``u6d-bench build`` says about a BOP tree's dataset name.

    Parameters
    ----------
    dataset : Dataset
        A BOP-layout dataset (``.dataset`` is its name).
    given : bool
        Whether the name came from ``--dataset`` (else from the folder name).

    Returns
    -------
    (line, warnings)
        The first output line (the name in use and where it came from), and warnings:
        no shipped specs for that name (with the known names), and the shipped spec sets
        whose objects (count and ``models_info.json`` diameters) the tree's equal.
    """
    name = str(getattr(dataset, "dataset", dataset.name))
    where = "from --dataset" if given else (
        f"from the folder name {Path(dataset.root).name!r}; --dataset NAME sets it")
    line = (f"dataset {name!r} ({where}): object names, symmetry_specs/{name}, the split "
            "name and the BOP toolkit's dataset rules follow it")
    shipped = shipped_spec_sets()
    notes = []
    spec_name = getattr(dataset, "spec_dataset", name)
    if spec_name not in shipped:
        notes.append(f"no shipped specs for {name!r}; known datasets: "
                     f"{', '.join(sorted(shipped)) or 'none'} (symmetry specs then come "
                     "from the tree's models_info.json)")
    info = dataset.models_info() if hasattr(dataset, "models_info") else {}
    diam = {int(k): float(v.get("diameter", "nan")) for k, v in info.items()
            if isinstance(v, dict)}
    for other, folder in sorted(shipped.items()):
        ref_path = folder / "models_info.json"
        if other == spec_name or not ref_path.is_file() or not diam:
            continue
        try:
            import json

            ref = {int(k): float(v["diameter"]) for k, v in
                   json.loads(ref_path.read_text()).items()}
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if sorted(ref) == sorted(diam) and all(
                abs(diam[k] - ref[k]) <= SAME_DIAMETER_RTOL * ref[k] for k in ref):
            notes.append(f"the tree looks like {other!r} (same {len(ref)} objects and "
                         f"diameters as symmetry_specs/{other}): pass --dataset {other} "
                         "to use its reviewed specs and names")
    return line, notes


def resolve_specs(
    dataset: Dataset, obj_ids, specs=None, assume_asymmetric: bool = False
) -> tuple[dict[int, SymmetrySpec], dict[int, str]]:
    """The spec of each object and where it came from (see the module docstring)."""
    chosen: dict[int, SymmetrySpec] = {}
    source: dict[int, str] = {}
    layers: list[tuple[dict[int, SymmetrySpec], str]] = []
    if specs is not None:
        layers.append(_read_specs_arg(specs))
    for d in spec_search_dirs(dataset.spec_dataset):
        if d.is_dir():
            found = read_spec_dir(d)
            if found:
                layers.append(({k: v for k, (v, _) in found.items()}, f"symmetry_specs/{d.name}"))
    ds = dataset.dataset_specs()
    if ds:
        layers.append((ds, "models_info.json"))
    for oid in obj_ids:
        for table, where in layers:
            if oid in table:
                chosen[oid], source[oid] = table[oid], where
                break
    missing = [o for o in obj_ids if o not in chosen]
    if missing:
        if not assume_asymmetric:
            looked = [str(d) for d in spec_search_dirs(dataset.spec_dataset)]
            absent = dataset.missing_spec_file()
            first = ""
            hint = (
                "annotate them (u6d-annotate-symmetry), pass --specs DIR, or pass "
                "--assume-asymmetric to treat them as having no symmetry."
            )
            if absent is not None:  # name the missing file before its consequence
                first = f"{absent} not found (the dataset's symmetries are read from it), so "
                hint = f"copy the dataset's {absent.name} into {absent.parent}; or " + hint
            raise U6DError(
                f"{first}no symmetry spec for objects {missing} (looked in "
                f"{', '.join(looked)}; the dataset ships none for them)",
                hint=hint,
            )
        for o in missing:
            chosen[o], source[o] = SymmetrySpec.none(), "assumed asymmetric"
    return chosen, source


# ---------------------------------------------------------------------- geometry
def _model_vertices_faces(obj: ObjectModel) -> tuple[np.ndarray, np.ndarray | None]:
    path = obj.mesh_path
    if path is None:
        raise U6DError("object has no model file", obj=obj.obj_id)
    path = Path(path)
    if path.suffix == ".xyz":  # YCB-Video points.xyz: vertices only
        from u6d_bench.geometry.mesh import _SCALE

        try:
            v = np.loadtxt(path, dtype=np.float64).reshape(-1, 3)
        except (OSError, ValueError) as e:
            raise U6DError(f"cannot read point file ({e})", path=path, obj=obj.obj_id) from None
        return v * _SCALE[obj.units], None
    try:
        mesh = obj.load_mesh()
    except U6DError as e:
        raise U6DError(e.message, path=e.path or path, obj=obj.obj_id, hint=e.hint) from None
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def evaluation_object(
    obj: ObjectModel,
    spec: SymmetrySpec,
    *,
    n_points: int,
    seed: int,
    use_vertices: bool,
    check_spec: bool = True,
) -> ObjectModel:
    """``obj`` with evaluation points, diameter and box diagonal (metres) and its spec."""
    v, f = _model_vertices_faces(obj)
    if len(v) == 0 or not np.isfinite(v).all():
        raise U6DError("model has no finite vertices", path=obj.mesh_path, obj=obj.obj_id)
    if use_vertices:
        pts = v
    else:
        if f is None:
            raise U6DError(
                "model is a point file without faces, so it cannot be sampled by area",
                path=obj.mesh_path,
                obj=obj.obj_id,
                hint="add a mesh (textured_simple.obj), or build with --vertices.",
            )
        try:
            if spec.case == SymmetryCase.SPHERE:
                # A sphere-symmetric surface is also symmetric under the point reflection
                # through its centre; pairing each sample with its reflection puts the
                # centroid exactly on the centre, the condition under which IADD's
                # centre distance is the exact infimum (docs/metrics.md).
                half = sample_surface(v, f, (n_points + 1) // 2, seed=seed)
                pts = np.concatenate([half, 2.0 * spec.sphere_center - half])
            else:
                pts = sample_surface(v, f, n_points, seed=seed)
        except U6DError as e:
            raise U6DError(e.message, path=obj.mesh_path, obj=obj.obj_id) from None
    d = diameter(v)
    if f is not None and spec.case > SymmetryCase.NONE and check_spec:
        worst, noise = spec_residual(
            v, f, pts if not use_vertices else sample_surface(v, f, n_points, seed=seed), spec, seed
        )
        if worst > SPEC_RESIDUAL_FACTOR * noise + SPEC_RESIDUAL_REL * d:
            warnings.warn(
                f"object {obj.obj_id} ({obj.name}): its symmetry spec ({spec.group_name}) does "
                f"not map the model onto itself (mean mismatch {worst * 1000:.2f} mm vs "
                f"{noise * 1000:.2f} mm sampling noise); check that the spec is in this "
                "dataset's model frame",
                U6DWarning,
                stacklevel=3,
            )
    if not (MIN_DIAMETER_M <= d <= MAX_DIAMETER_M):
        guess = "mm read as m" if d > MAX_DIAMETER_M else "m read as mm"
        raise U6DError(
            f"model diameter is {d:.4g} m, implausible for an object (units {obj.units!r}; "
            f"looks like {guess})",
            path=obj.mesh_path,
            obj=obj.obj_id,
            hint="check the model's units: GraspNet and YCB-Video models are in m, BOP in mm.",
        )
    from u6d_bench.geometry.units import mesh_unit_warning

    odd = mesh_unit_warning(d, obj.units if obj.units in ("m", "mm", "cm") else "m",
                            fix="check the model's units (BOP: mm; GraspNet, YCB-V: m)")
    if odd:  # inside the hard limits above, but not a plausible object size
        warnings.warn(f"object {obj.obj_id} ({obj.name}): {odd}", U6DWarning, stacklevel=3)
    return ObjectModel(
        obj_id=obj.obj_id,
        name=obj.name,
        mesh_path=obj.mesh_path,
        units=obj.units,
        spec=spec,
        points=np.ascontiguousarray(pts, dtype=np.float64),
        diameter_m=d,
        box_diagonal_m=box_diagonal(v),
    )


#: a spec element whose mean surface mismatch exceeds this many times the sampling noise
#: (plus 0.5 % of the diameter) is reported as not a symmetry of the model
SPEC_RESIDUAL_FACTOR = 3.0
SPEC_RESIDUAL_REL = 0.005


def spec_elements_for_check(spec: SymmetrySpec, max_elements: int = 8):
    """A few elements of ``spec`` (identity excluded) to test against the geometry."""
    from u6d_bench.geometry.transforms import random_rotations, rotation_about_line

    if spec.case == SymmetryCase.SPHERE:
        R = random_rotations(4, 0)
        c = spec.sphere_center
        return R, c - R @ c
    R, t = spec.R[1:], spec.t[1:]
    if spec.case == SymmetryCase.AXIS:
        ang = np.radians([50.0, 137.0, 180.0, 251.0])
        Ra, ta = rotation_about_line(spec.axis, spec.axis_point, ang)
        R, t = np.concatenate([Ra, R]), np.concatenate([ta, t])
    return R[:max_elements], t[:max_elements]


def spec_residual(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, spec: SymmetrySpec, seed: int
) -> tuple[float, float]:
    """(worst mean mismatch of an element, sampling noise), metres.

    A second, independent surface sample is moved by each element and its mean distance
    to the nearest evaluation point is compared with the same distance unmoved (the
    noise floor of the sampling). A true symmetry keeps the two alike.
    """
    from scipy.spatial import cKDTree

    if spec.case == SymmetryCase.NONE:
        return 0.0, 0.0
    other = sample_surface(vertices, faces, len(points), seed=seed + 1)
    tree = cKDTree(points)
    noise = float(tree.query(other)[0].mean())
    R, t = spec_elements_for_check(spec)
    moved = np.einsum("kij,nj->kni", R, other) + t[:, None, :]
    d = tree.query(moved.reshape(-1, 3))[0].reshape(len(R), -1).mean(axis=1)
    return float(d.max()), noise


def check_units(objects: dict[int, ObjectModel], gt: GTTable) -> None:
    """mm/m confusion: compare each object's camera distances with its size."""
    dist = np.linalg.norm(gt.t_m, axis=1)
    for oid, o in objects.items():
        sel = gt.obj_id == oid
        if not sel.any():
            continue
        med = float(np.median(dist[sel]))
        ratio = med / o.diameter_m
        if ratio > MAX_DIST_RATIO or ratio < MIN_DIST_RATIO:
            why = (
                "translations look like mm read as m (or the model like m read as mm)"
                if ratio > MAX_DIST_RATIO
                else "the camera would be inside the object: translations look like m "
                "read as mm (or the model like mm read as m)"
            )
            raise U6DError(
                f"median GT distance {med:.4g} m vs model diameter {o.diameter_m:.4g} m: {why}",
                path=o.mesh_path,
                obj=oid,
                hint="check the units of the pose files and of the model (docs/datasets.md).",
            )


def _check_info_diameters(dataset: Dataset, objects: dict[int, ObjectModel]) -> None:
    stated = getattr(dataset, "info_diameters_m", lambda: {})()
    for oid, o in objects.items():
        if oid in stated and stated[oid] > 0:
            r = o.diameter_m / stated[oid]
            if r > 100 or r < 0.01:
                raise U6DError(
                    f"model diameter {o.diameter_m:.4g} m but models_info.json says "
                    f"{stated[oid]:.4g} m: the model file is not in mm",
                    path=o.mesh_path,
                    obj=oid,
                    hint="BOP models must be in mm; convert the model.",
                )
            if abs(r - 1) > 0.05:
                warnings.warn(
                    f"object {oid}: diameter of the model ({o.diameter_m * 1000:.1f} mm) differs "
                    f"from models_info.json ({stated[oid] * 1000:.1f} mm) by {abs(r - 1):.0%}",
                    U6DWarning,
                    stacklevel=3,
                )


def _visibility(dataset: Dataset, gt: GTTable) -> dict:
    """The manifest's visibility block; warns where the layout has visibility files but
    some GT instances got none (BOP19's visibility filter then cannot be applied)."""
    from u6d_bench.datasets.visibility import visibility_record

    rec = visibility_record(gt.visib_fract, dataset.visibility_source)
    if dataset.visibility_source is not None and rec["status"] != "known" and len(gt):
        files = dataset.missing_visibility_files()
        n = len(files)
        where = f" ({n} scene{'s' * (n > 1)} lack{'s' * (n == 1)} it, e.g. {files[0]})" if n else ""
        warnings.warn(
            f"visibility unknown for {len(gt) - rec['known_for']} of {len(gt)} GT instances: "
            f"no {dataset.visibility_source}{where}. The bundle records this and "
            f"u6d-eval --bop19 refuses it (BOP19 scores only instances with visib_fract >= "
            f"0.1); copy the dataset's {dataset.visibility_source} files and rebuild.",
            U6DWarning,
            stacklevel=3,
        )
    return rec


# ---------------------------------------------------------------------- build
def collect(dataset: Dataset) -> tuple[ImageTable, GTTable]:
    """Read every frame's camera and GT (no images) into the two column tables."""
    sc, im, K, w, h = [], [], [], [], []
    g_sc, g_im, g_obj, g_R, g_t, g_vf = [], [], [], [], [], []
    for fr in dataset.frames():
        sc.append(fr.scene_id)
        im.append(fr.im_id)
        K.append(fr.K)
        w.append(fr.width)
        h.append(fr.height)
        for g in dataset.gt(fr):
            g_sc.append(g.scene_id)
            g_im.append(g.im_id)
            g_obj.append(g.obj_id)
            g_R.append(g.R)
            g_t.append(g.t_m)
            g_vf.append(g.visib_fract)
    n, m = len(sc), len(g_obj)
    images = ImageTable(
        scene_id=np.array(sc, dtype=np.int64).reshape(n),
        im_id=np.array(im, dtype=np.int64).reshape(n),
        K=np.array(K, dtype=np.float64).reshape(n, 3, 3),
        width=np.array(w, dtype=np.int64).reshape(n),
        height=np.array(h, dtype=np.int64).reshape(n),
    )
    gt = GTTable(
        scene_id=np.array(g_sc, dtype=np.int64).reshape(m),
        im_id=np.array(g_im, dtype=np.int64).reshape(m),
        obj_id=np.array(g_obj, dtype=np.int64).reshape(m),
        R=np.array(g_R, dtype=np.float64).reshape(m, 3, 3),
        t_m=np.array(g_t, dtype=np.float64).reshape(m, 3),
        visib_fract=np.array(g_vf, dtype=np.float64).reshape(m),
    )
    return images, gt


def build_bundle(
    dataset: Dataset,
    out_path: str | Path,
    *,
    n_points: int = 2000,
    seed: int = 0,
    use_vertices: bool = False,
    specs=None,
    assume_asymmetric: bool = False,
    command: str | None = None,
    name: str | None = None,
    with_depth: bool | None = None,
    with_masks: bool | None = None,
) -> Bundle:
    """Build ``dataset``'s split into a bundle file and return it loaded.

    Parameters
    ----------
    dataset : Dataset
        A loader (see :func:`~u6d_bench.datasets.base.open_dataset`).
    out_path : str or Path
        The ``.u6d`` file to write (atomically; an existing file is replaced only on success).
    n_points : int
        Area-uniform surface samples per object (ignored with ``use_vertices``). Objects with
        a spherical symmetry get ``ceil(n / 2)`` samples plus their reflections through the
        sphere centre, so that the points' centroid is exactly the centre.
    seed : int
        Seed of the surface sampling (the same for every object).
    use_vertices : bool
        Use the mesh vertices as evaluation points instead.
    specs : path or dict, optional
        Symmetry specs overriding every other source (module docstring).
    assume_asymmetric : bool
        Objects without any spec get "no symmetry" instead of an error.
    command : str, optional
        The command line, recorded in the manifest.
    name : str, optional
        The split name to register under (default ``dataset.name``, e.g. ``novel``).
    with_depth : bool, optional
        Also store what VSD needs (depth of the images with GT, their scale and K, the
        meshes; :mod:`u6d_bench.datasets.depth_store`). Default: for BOP-layout trees
        whose images have depth.
    with_masks : bool, optional
        Store the 2D ground truth of ``u6d-eval --coco`` (visible masks, boxes;
        :mod:`u6d_bench.datasets.masks`). Default: where the tree has them (BOP trees with
        ``mask_visib/`` or ``scene_gt_coco.json``); elsewhere the bundle says that 2D
        scoring is unavailable. ``True`` makes their absence an error.

    Returns
    -------
    Bundle
    """
    if n_points < 1 and not use_vertices:
        raise U6DError(f"n_points must be positive, got {n_points}")
    images, gt = collect(dataset)
    if len(images) == 0:
        raise U6DError(f"split {dataset.split!r} has no images", path=dataset.root)
    if len(gt) == 0:
        raise U6DError(
            f"split {dataset.split!r} has no GT instances: nothing to evaluate",
            path=dataset.root,
        )
    models = dataset.objects()
    used = sorted(int(i) for i in np.unique(gt.obj_id))
    specs_of, spec_source = resolve_specs(dataset, used, specs, assume_asymmetric)
    objects = {
        oid: evaluation_object(
            models[oid], specs_of[oid], n_points=n_points, seed=seed, use_vertices=use_vertices
        )
        for oid in used
    }
    _check_info_diameters(dataset, objects)
    check_units(objects, gt)
    root = dataset.root.resolve()
    for oid, o in objects.items():  # mesh paths relative to the dataset root travel better
        if o.mesh_path is not None and Path(o.mesh_path).resolve().is_relative_to(root):
            objects[oid] = replace(o, mesh_path=Path(o.mesh_path).resolve().relative_to(root))
    visibility = _visibility(dataset, gt)
    manifest = {
        "split": name or dataset.name,
        "source": dataset.kind,
        "source_split": dataset.split,
        "source_root": str(root),
        "camera": dataset.camera or "",
        "command": command or "",
        "points": "mesh vertices" if use_vertices else f"{n_points} area-uniform surface samples",
        "seed": seed,
        "units": "m",
        "pose": "model -> camera",
        "spec_sources": {str(k): v for k, v in sorted(spec_source.items())},
        "visibility": visibility,
        **dataset.provenance(),
        **dataset.rotation_stats(),
    }
    extra = None
    if with_depth is None:
        with_depth = has_depth(dataset)
    if with_depth:
        from u6d_bench.datasets.depth_store import vsd_members

        extra = vsd_members(dataset, objects, gt,
                            dataset_name=str(getattr(dataset, "dataset", "")))
        manifest["depth"] = "vsd/ (depth images of the images with GT, meshes)"
    # BOP trees also keep what the toolkit reads, raw, for --bop19/--bop24 (bop_tables.py).
    bop = None
    if hasattr(dataset, "bop_tables"):
        try:
            bop = dataset.bop_tables()
            manifest["bop_tables"] = "stored"
        except U6DError as e:
            manifest["bop_tables"] = f"not stored: {e.message}"
            warnings.warn(f"the bundle will not support --bop19/--bop24: {e}", U6DWarning,
                          stacklevel=2)
    if with_masks is not False:
        from u6d_bench.datasets.masks import coco_gt_or_reason

        coco, manifest["coco_gt"] = coco_gt_or_reason(dataset, bop, required=bool(with_masks))
        if coco:
            extra = {**(extra or {}), **coco}
    else:
        manifest["coco_gt"] = "not stored: built with --no-masks"
    path = write_bundle(out_path, objects=objects, gt=gt, images=images, manifest=manifest,
                        bop=bop, extra_members=extra)
    return load_bundle(path)


def has_depth(dataset: Dataset) -> bool:
    """True for a BOP-layout tree whose first image has a depth PNG."""
    if getattr(dataset, "kind", "") not in ("bop", "synthetic"):
        return False
    fr = next(iter(dataset.frames()), None)
    return fr is not None and fr.depth_path is not None and Path(fr.depth_path).is_file()
