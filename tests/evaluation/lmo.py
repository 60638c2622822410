"""A small real bundle for tests: LM-O scene 2, objects 1 (ape) and 11 (glue, C2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from u6d_bench.datasets.bundle import Bundle, load_bundle, write_bundle
from u6d_bench.geometry.mesh import box_diagonal, diameter
from u6d_bench.records import GTTable, ImageTable, ObjectModel, ResultTable
from u6d_bench.symmetry.spec import SymmetrySpec

DATA = Path(__file__).resolve().parent.parent / "data" / "evaluation"
SCENE = 2
#: BOP models_info.json symmetries_discrete of LM-O glue (mm).
GLUE_SYM = [-0.999633, 0.026679, 0.00479336, -0.262139, -0.0266744, -0.999644, 0.00100504,
            -0.197966, 0.00481847, 0.000876815, 0.999988, 0.0321652, 0, 0, 0, 1]
NAMES = {1: "ape", 11: "glue"}


def lmo_objects(n_points: int = 800) -> dict[int, ObjectModel]:
    """Objects 1 and 11 with every k-th vertex as evaluation points (metres)."""
    out = {}
    for oid, name in NAMES.items():
        mesh = trimesh.load(DATA / f"obj_{oid:06d}.ply", process=False)
        v = np.asarray(mesh.vertices, dtype=np.float64) / 1000.0
        pts = v[:: max(1, len(v) // n_points)]
        if oid == 11:
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # BOP's rounded matrix is re-orthonormalised
                spec = SymmetrySpec.from_bop({"symmetries_discrete": [GLUE_SYM]}, obj=oid)
        else:
            spec = SymmetrySpec.none()
        out[oid] = ObjectModel(
            obj_id=oid, name=name, units="mm", spec=spec, points=pts,
            diameter_m=diameter(v), box_diagonal_m=box_diagonal(v),
        )
    return out


def lmo_tables(obj_ids=(1, 11)) -> tuple[GTTable, ImageTable]:
    gt = json.loads((DATA / "scene_gt.json").read_text())
    cam = json.loads((DATA / "camera.json").read_text())
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]])
    rows = [(int(im), g) for im, gs in gt.items() for g in gs if g["obj_id"] in obj_ids]
    n = len(rows)
    table = GTTable(
        scene_id=np.full(n, SCENE, dtype=np.int64),
        im_id=np.array([im for im, _ in rows], dtype=np.int64),
        obj_id=np.array([g["obj_id"] for _, g in rows], dtype=np.int64),
        R=np.array([g["cam_R_m2c"] for _, g in rows], dtype=np.float64).reshape(n, 3, 3),
        t_m=np.array([g["cam_t_m2c"] for _, g in rows], dtype=np.float64) / 1000.0,
        visib_fract=np.full(n, np.nan),
    )
    ims = np.array(sorted(int(k) for k in gt), dtype=np.int64)
    images = ImageTable(
        scene_id=np.full(len(ims), SCENE, dtype=np.int64), im_id=ims,
        K=np.repeat(K[None], len(ims), axis=0),
        width=np.full(len(ims), cam["width"], dtype=np.int64),
        height=np.full(len(ims), cam["height"], dtype=np.int64),
    )
    return table, images


def lmo_bop_tables(obj_ids=(1, 11)):
    """The raw BOP tables of the same scene: GT rotations as stored, vertices in mm.

    The shipped scene has no scene_gt_info.json: every instance is taken as fully visible.
    """
    from u6d_bench.datasets.bop_tables import make_tables, read_ply_vertices
    from u6d_bench.geometry.mesh import diameter as diam

    doc = json.loads((DATA / "scene_gt.json").read_text())
    cam = json.loads((DATA / "camera.json").read_text())
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]])
    rows = [(int(im), k, g) for im, gs in sorted(doc.items(), key=lambda x: int(x[0]))
            for k, g in enumerate(gs)]
    n = len(rows)
    gt = {"scene_id": np.full(n, SCENE, np.int64),
          "im_id": np.array([r[0] for r in rows], np.int64),
          "obj_id": np.array([r[2]["obj_id"] for r in rows], np.int64),
          "gt_id": np.array([r[1] for r in rows], np.int64),
          "R": np.array([r[2]["cam_R_m2c"] for r in rows], np.float64).reshape(n, 3, 3),
          "t_mm": np.array([r[2]["cam_t_m2c"] for r in rows], np.float64).reshape(n, 3),
          "visib_fract": np.ones(n)}
    keep = np.isin(gt["obj_id"], obj_ids)
    gt = {k: v[keep] for k, v in gt.items()}
    ims = np.array(sorted(int(k) for k in doc), np.int64)
    images = {"scene_id": np.full(len(ims), SCENE, np.int64), "im_id": ims,
              "K": np.repeat(K[None], len(ims), axis=0),
              "width": np.full(len(ims), cam["width"], np.int64)}
    vertices = {o: read_ply_vertices(DATA / f"obj_{o:06d}.ply") for o in obj_ids}
    info = {o: {"diameter": float(diam(vertices[o]))} for o in obj_ids}
    if 11 in info:
        info[11]["symmetries_discrete"] = [GLUE_SYM]
    return make_tables("lmo", gt, images, info, vertices)


def build_lmo_bundle(folder: Path) -> Bundle:
    """Write and load the bundle (exercises the real bundle format)."""
    gt, images = lmo_tables()
    path = write_bundle(
        Path(folder) / "lmo-test.u6d", objects=lmo_objects(), gt=gt, images=images,
        manifest={"split": "lmo-test", "source": "bop", "source_split": "test",
                  "camera": "primesense", "command": "tests/evaluation/lmo.py"},
        bop=lmo_bop_tables(),
    )
    return load_bundle(path)


def gt_results(bundle: Bundle, shift: float = 0.0) -> ResultTable:
    """Estimates equal to the bundle's GT, translations moved by ``shift`` (metres, each
    axis); score 1, 0.1 s per image."""
    gt = bundle.gt
    n = len(gt)
    return ResultTable(scene_id=gt.scene_id, im_id=gt.im_id, obj_id=gt.obj_id,
                       score=np.ones(n), R=gt.R, t_m=gt.t_m + shift, time_s=np.full(n, 0.1),
                       line=np.zeros(n, np.int64))


_CACHE: list[Bundle] = []


def cached_lmo_bundle() -> Bundle:
    """One bundle per test process (building it reads two ASCII PLYs: a few seconds)."""
    if not _CACHE:
        import tempfile

        _CACHE.append(build_lmo_bundle(Path(tempfile.mkdtemp(prefix="u6d-lmo-"))))
    return _CACHE[0]
