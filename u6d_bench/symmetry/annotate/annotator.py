"""Annotate one mesh: prepare it, run the geometric and appearance searches, report.

The entry points are :func:`annotate_mesh` (a trimesh mesh in metres) and
:func:`annotate_file` (a path; units detected or given).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.geometry.mesh import diameter
from u6d_bench.symmetry.annotate import candidates as cand
from u6d_bench.symmetry.annotate.classification import Budget, Classification, classify
from u6d_bench.symmetry.annotate.colour import colour_source
from u6d_bench.symmetry.annotate.surface import (
    face_areas_normals,
    local_planes,
    sample,
    smoothed,
)
from u6d_bench.symmetry.annotate.verification import Verifier
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

#: Above this many faces the mesh is subsampled (with a warning).
MAX_FACES = 2_000_000
#: A bounding-box diagonal above this (in file units) means the file is in millimetres.
MM_DIAGONAL = 5.0
#: Default RGB distance (channels in [0, 1]) that counts as one tolerance of mismatch.
COLOUR_TOL = 0.25


@dataclass(frozen=True)
class Options:
    """Annotation settings (see ``u6d-annotate-symmetry --help``).

    ``tol_rel`` is a fraction of the diameter, or ``"auto"`` (the default, here and on
    the command line): 2.5 % for a mesh that looks scanned, 1 % otherwise
    (:func:`~u6d_bench.symmetry.annotate.scan.auto_tolerance`; the annotation's
    ``tol_rel`` and ``tol_note`` say which was used and why).
    """

    tol_rel: float | str = "auto"
    max_order: int = 12
    texture: str = "auto"  # auto | on | off
    seed: int = 0
    time_budget: float = 60.0
    n_reference: int = 30_000
    n_probes: int = 2_000
    colour_tol: float = COLOUR_TOL
    max_faces: int = MAX_FACES

    def __post_init__(self):
        if self.tol_rel != "auto" and not (
                isinstance(self.tol_rel, (int, float)) and 0 < self.tol_rel < 0.5):
            raise U6DError(f"tol-rel must be auto or a number in (0, 0.5), got "
                           f"{self.tol_rel!r}")
        if not 2 <= self.max_order <= 60:
            raise U6DError(f"max-order must be in 2..60, got {self.max_order}")
        if self.texture not in ("auto", "on", "off"):
            raise U6DError(f"texture must be auto, on or off, got {self.texture!r}")
        if self.time_budget <= 0:
            raise U6DError(f"time-budget must be positive, got {self.time_budget}")


@dataclass(frozen=True, eq=False)
class Annotation:
    """Result for one mesh.

    Attributes
    ----------
    geometric : Classification
        Shape only.
    appearance : Classification or None
        Colour-aware (the symmetries colour does not resolve); None when not run.
    spec : SymmetrySpec
        The one to ship: appearance where run, else geometric.
    diameter_m, time_s : float
    units : str
        Units the file was read in ("m", "mm", "cm").
    units_note : str
        How they were decided.
    colour_note : str
        Which colour source was used, or why none.
    n_faces : int
    notes : tuple of str
        Warnings (subsampled, open mesh, ...).
    path : Path or None
    samples : (N, 3) float or None
        Surface samples (metres) for plots.
    bounds_m : (2, 3) float or None
        Vertex bounding box (min, max), metres, for ``models_info.json``.
    """

    geometric: Classification
    appearance: Classification | None
    diameter_m: float
    time_s: float
    units: str = "m"
    units_note: str = ""
    colour_note: str = ""
    n_faces: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    path: Path | None = None
    samples: np.ndarray | None = None
    bounds_m: np.ndarray | None = None
    #: The tolerance used (fraction of the diameter) and how it was chosen.
    tol_rel: float = 0.01
    tol_note: str = ""

    @property
    def spec(self) -> SymmetrySpec:
        return (self.appearance or self.geometric).spec

    @property
    def complete(self) -> bool:
        return self.geometric.complete and (self.appearance is None or self.appearance.complete)


def _check_mesh(mesh, path) -> None:
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        raise U6DError(
            f"expected a triangle mesh, got {type(mesh).__name__}",
            path=path,
            hint="give a mesh with faces; a point cloud has no surface to check symmetry on.",
        )
    if len(mesh.faces) == 0:
        raise U6DError(
            "mesh has no faces (a point cloud?)",
            path=path,
            hint="give a mesh with triangles, or reconstruct a surface from the points first.",
        )
    if not np.isfinite(np.asarray(mesh.vertices)).all():
        raise U6DError("mesh vertices contain NaN or inf", path=path, hint="repair the mesh.")


def annotate_mesh(mesh, options: Options | None = None, *, path=None, units="m", units_note=""):
    """Annotate a trimesh mesh whose vertices are in metres.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    options : Options
    path : optional, for messages.

    Returns
    -------
    Annotation
    """
    o = options or Options()
    t0 = time.perf_counter()
    _check_mesh(mesh, path)
    notes: list[str] = []
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    rng = np.random.default_rng(o.seed)
    colour_fn, colour_note = (None, "texture off") if o.texture == "off" else colour_source(mesh)
    if o.texture == "on" and colour_fn is None:
        raise U6DError(
            f"--texture on, but the mesh has no usable colour ({colour_note})",
            path=path,
            hint="use --texture auto or off, or give a mesh with vertex colours or a texture.",
        )
    face_sel = None
    if len(F) > o.max_faces:
        face_sel = np.sort(rng.choice(len(F), o.max_faces, replace=False))
        msg = (
            f"mesh has {len(F)} faces; using a random {o.max_faces} of them "
            "(decimate the mesh for a faster and exact run)"
        )
        notes.append(msg)
        warnings.warn(U6DWarning(f"{path or 'mesh'}: {msg}"), stacklevel=2)
    Fs = F if face_sel is None else F[face_sel]
    area, _ = face_areas_normals(V, Fs)
    if not np.isfinite(area.sum()) or area.sum() <= 1e-18:
        raise U6DError(
            "mesh has zero surface area (every face is degenerate)",
            path=path,
            hint="check the file; a flat or collapsed mesh has no orientation to annotate.",
        )

    cf = None
    if colour_fn is not None:

        def colour(idx, bary):
            return colour_fn(idx if face_sel is None else face_sel[idx], bary)

        cf = colour
    raw = sample(V, Fs, o.n_reference, rng, cf, area)
    planes = local_planes(raw)
    ref = smoothed(raw, planes)
    probes = smoothed(sample(V, Fs, o.n_probes, rng, cf, area), planes)
    used_v = np.unique(Fs)
    diam = diameter(V[used_v])
    if diam <= 0:
        raise U6DError("mesh has zero extent", path=path)
    c0 = ref.points.mean(axis=0)
    if o.tol_rel == "auto":
        from u6d_bench.symmetry.annotate.scan import auto_tolerance

        tol_rel, tol_note = auto_tolerance(V, Fs)
    else:
        tol_rel, tol_note = float(o.tol_rel), "given"
    tol = tol_rel * diam
    # Unrefined axes are a few degrees off: screen loosely, but not 3x a large tolerance.
    screen = min(3.0 * tol, tol + 0.02 * diam)
    budget = Budget(o.time_budget, start=t0)  # the budget covers sampling too
    geo_ver = Verifier(ref, probes, tol, screen)
    geo = classify(geo_ver, c0, max_order=o.max_order, budget=budget, seed=o.seed)
    app = None
    if cf is not None:
        if geo.spec.case == SymmetryCase.NONE:
            app = geo
        else:
            ver = Verifier(ref, probes, tol, screen, colour_tol=o.colour_tol)
            extra = [cand.colour_axes(probes.points, c0, probes.colours)]
            extra += [np.array([a.direction for a in geo.axes]).reshape(-1, 3)]
            app = classify(
                ver,
                c0,
                max_order=o.max_order,
                budget=budget,
                extra_axes=np.concatenate(extra),
                flip_steps=72,
                seed=o.seed,
            )
    return Annotation(
        geometric=geo,
        appearance=app,
        diameter_m=diam,
        time_s=time.perf_counter() - t0,
        units=units,
        units_note=units_note,
        colour_note=colour_note,
        n_faces=len(F),
        notes=tuple(notes),
        path=None if path is None else Path(path),
        samples=probes.points,
        bounds_m=np.stack([V[used_v].min(axis=0), V[used_v].max(axis=0)]),
        tol_rel=tol_rel,
        tol_note=tol_note,
    )


def detect_units(mesh) -> tuple[str, str]:
    """Guess metres or millimetres from the bounding-box diagonal (file units)."""
    ext = np.ptp(np.asarray(mesh.vertices, dtype=np.float64), axis=0)
    diag = float(np.linalg.norm(ext))
    if diag > MM_DIAGONAL:
        return "mm", f"assumed mm: bounding-box diagonal is {diag:.4g} file units (> {MM_DIAGONAL})"
    return "m", f"assumed m: bounding-box diagonal is {diag:.4g} file units (<= {MM_DIAGONAL})"


def load_any(path):
    """Load a mesh file with trimesh (no unit scaling); U6DError on anything but a mesh."""
    import trimesh

    path = Path(path)
    if not path.exists():
        raise U6DError("file not found", path=path, hint="check the path.")
    if path.is_dir():
        raise U6DError("is a folder", path=path, hint="give a mesh file, or use batch mode.")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as e:  # trimesh raises many types for broken or unknown files
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise U6DError(
            f"cannot read as a mesh ({msg})",
            path=path,
            hint="give an OBJ, PLY, STL, GLB or OFF file.",
        ) from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise U6DError(
                "file holds no triangle mesh (a point cloud or an empty scene?)",
                path=path,
                hint="give a mesh with faces.",
            )
        loaded = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    if isinstance(loaded, trimesh.PointCloud):
        raise U6DError(
            "file is a point cloud, not a mesh",
            path=path,
            hint="reconstruct a surface (e.g. Poisson) and annotate that mesh.",
        )
    return loaded


def annotate_file(path, options: Options | None = None, units: str | None = None) -> Annotation:
    """Annotate a mesh file; ``units`` None = detect m / mm from its size."""
    mesh = load_any(path)
    _check_mesh(mesh, path)
    if units is None or units == "auto":
        units, note = detect_units(mesh)
    else:
        scale = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}
        if units not in scale:
            raise U6DError(f"unknown units {units!r}", hint="use auto, m, mm or cm.")
        note = f"units {units} (given)"
    s = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}[units]
    if s != 1.0:
        mesh.apply_scale(s)
    from u6d_bench.geometry.units import mesh_unit_warning

    odd = mesh_unit_warning(float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))), units,
                            given="given" in note)
    if odd:  # a 3.6 mm part read as 3.6 m: say so (annotating it is still possible)
        note += f"; WARNING: {odd}"
    missing = missing_texture(path)
    try:
        out = annotate_mesh(mesh, options, path=path, units=units, units_note=note)
    except U6DError as e:
        if missing and (options or Options()).texture == "on":  # not "texture is constant"
            raise U6DError(f"--texture on, but the {missing}", path=path,
                           hint="copy the texture files beside the mesh, or use "
                           "--texture auto or off.") from e
        raise
    if missing and out.appearance is None and (options or Options()).texture != "off":
        # trimesh stands a constant 2x2 image in for a texture file it cannot find
        from dataclasses import replace

        out = replace(out, colour_note=missing)
    if odd:  # after the mesh's own errors, which come first
        warnings.warn(U6DWarning(f"{path}: {odd}"), stacklevel=2)
    return out


def missing_texture(path) -> str | None:
    """What an OBJ's material references that is not on disk: its ``mtllib`` file or a
    texture image (``map_Kd``) of it; None when all are there or it is not an OBJ."""
    path = Path(path)
    if path.suffix.lower() != ".obj":
        return None
    libs = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("mtllib"):
                    libs += line.split(None, 1)[1:]
    except OSError:
        return None
    for lib in (x.strip() for x in libs):
        mtl = path.parent / lib
        if not mtl.is_file():
            return (f"texture file is MISSING: {mtl.name} (the material library that "
                    f"{path.name} names) is not in {path.parent}; copy it and its images "
                    "there to check appearance")
        try:
            text = mtl.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        for line in text.splitlines():
            parts = line.split()
            if parts and parts[0].lower() in ("map_kd", "map_ka") and len(parts) > 1:
                image = mtl.parent / parts[-1]
                if not image.is_file():
                    return (f"texture file is MISSING: {parts[-1]} ({parts[0]} in "
                            f"{mtl.name}) is not in {mtl.parent}; copy it there to check "
                            "appearance")
    return None
