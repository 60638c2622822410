"""BOP trees and result files for the conformance suite, made by the tests.

``lmo_like_tree``: decimated LM-O models (ape, eggbox, glue: ``tests/data/symmetry``, see
its SOURCES.md) with their BOP symmetries, plus a cylinder whose models_info entry has a
discrete half-turn about its own continuous axis; two scenes with generated GT: raw
rotations off orthonormal by ~1e-3 (as BOP's rounded ones), several instances of one
object per image, visibilities under 0.1 and tied ones, a target for an object absent
from its image, BOP24 targets in a shuffled order.

``estimates``: noisy estimates spanning the thresholds, symmetric twins, duplicates,
tied scores (within a group and across images), estimates for objects not in the image,
missing estimates, one image with more than 100 estimates (BOP24's cap), and half the
rows written with 6 decimals (rotations off orthonormal by ~1e-6, as many submissions).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from u6d_bench.geometry.transforms import random_rotations, rotation_about_axis

DATA = Path(__file__).resolve().parents[1] / "data" / "symmetry"
K_LMO = [572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0]
EGGBOX = [-0.999964, -0.00333777, -0.0077452, 0.232611, 0.00321462, -0.999869, 0.0158593,
          0.694388, -0.00779712, 0.0158338, 0.999844, -0.0792063, 0, 0, 0, 1]
GLUE = [-0.999633, 0.026679, 0.00479336, -0.262139, -0.0266744, -0.999644, 0.00100504,
        -0.197966, 0.00481847, 0.000876815, 0.999988, 0.0321652, 0, 0, 0, 1]
#: half-turn about the cylinder's own axis (z through (0, 15, 0)): BOP keeps it.
CYL_HALF_TURN = [-1, 0, 0, 0, 0, -1, 0, 30.0, 0, 0, 1, 0, 0, 0, 0, 1]
SCORES = (0.3, 0.5, 0.7, 0.9)


def _write_json(path: Path, doc) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))


def _models(models: Path) -> dict[int, dict]:
    import trimesh

    from u6d_bench.datasets.bop_tables import read_ply_vertices
    from u6d_bench.geometry.mesh import diameter

    models.mkdir(parents=True, exist_ok=True)
    for oid, name in ((1, "ape"), (10, "eggbox"), (11, "glue")):
        shutil.copy(DATA / f"lmo_obj_{oid:06d}_{name}_decimated.ply", models / f"obj_{oid:06d}.ply")
    cyl = trimesh.creation.cylinder(radius=30.0, height=90.0, sections=20)
    cyl.apply_translation([0.0, 15.0, 0.0])
    cyl.export(models / "obj_000020.ply", encoding="ascii")  # an ASCII model too
    info = {}
    for oid in (1, 10, 11, 20):
        v = read_ply_vertices(models / f"obj_{oid:06d}.ply")
        lo, hi = v.min(0), v.max(0)
        # BOP rounds its diameters; the BOP modes must use this value, not the vertices'.
        info[oid] = {"diameter": round(float(diameter(v)), 3),
                     "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
                     "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]),
                     "size_z": float(hi[2] - lo[2])}
    info[10]["symmetries_discrete"] = [EGGBOX]
    info[11]["symmetries_discrete"] = [GLUE]
    info[20]["symmetries_continuous"] = [{"axis": [0, 0, 1], "offset": [0, 15.0, 0]}]
    info[20]["symmetries_discrete"] = [CYL_HALF_TURN]
    _write_json(models / "models_info.json", {str(k): v for k, v in info.items()})
    (models.parent / "models_eval").symlink_to("models")
    return info


#: per scene, per image: (obj_id, visib_fract) of each instance, scene_gt.json order
LAYOUT = {
    2: {0: [(11, 0.9), (11, 0.04), (11, 0.5), (10, 0.7), (1, 0.3)],
        1: [(11, 0.5), (11, 0.5), (20, 0.8), (10, 0.08)],
        2: [(1, 0.95), (1, 0.02), (20, 0.6), (11, 0.35)],
        3: [(10, 0.0), (20, 0.4), (11, 0.75), (11, 0.09)]},
    3: {0: [(20, 0.9), (20, 0.3), (1, 0.6)],
        1: [(11, 0.06), (10, 0.85), (1, 0.45)],
        2: [(10, 0.5), (11, 0.7)]},
}


def lmo_like_tree(root: Path, seed: int = 0) -> dict:
    """Write the tree under ``root`` (its folder name is the dataset name); return facts."""
    rng = np.random.default_rng(seed)
    info = _models(root / "models")
    _write_json(root / "camera.json", {"cx": K_LMO[2], "cy": K_LMO[5], "fx": K_LMO[0],
                                       "fy": K_LMO[4], "width": 640, "height": 480,
                                       "depth_scale": 1.0})
    t19, t24 = [], []
    for s, images in LAYOUT.items():
        gt, gti, cam = {}, {}, {}
        for im, inst in images.items():
            R = random_rotations(len(inst), seed * 100 + s * 10 + im)
            # BOP-like raw matrices: off orthonormal by ~1e-3, stored with 8 decimals
            R = np.round(R + rng.normal(scale=1e-3, size=R.shape), 8)
            t = np.stack([rng.uniform(-120, 120, len(inst)), rng.uniform(-90, 90, len(inst)),
                          rng.uniform(600, 1000, len(inst))], 1)
            gt[str(im)] = [{"cam_R_m2c": R[k].ravel().tolist(),
                            "cam_t_m2c": np.round(t[k], 6).tolist(), "obj_id": o}
                           for k, (o, _) in enumerate(inst)]
            gti[str(im)] = [{"visib_fract": v, "px_count_visib": int(1000 * v)} for _, v in inst]
            cam[str(im)] = {"cam_K": K_LMO, "depth_scale": 1.0}
            t24.append({"scene_id": s, "im_id": im})
            counts: dict[int, int] = {}
            for o, v in inst:
                counts[o] = counts.get(o, 0) + (v >= 0.1)
            for o, n in sorted(counts.items()):
                if n > 0:
                    t19.append({"im_id": im, "inst_count": int(n), "obj_id": o, "scene_id": s})
        folder = root / "test" / f"{s:06d}"
        _write_json(folder / "scene_gt.json", gt)
        _write_json(folder / "scene_gt_info.json", gti)
        _write_json(folder / "scene_camera.json", cam)
    # a target for an object absent from its image (estimates for it can match nothing)
    t19.append({"im_id": 0, "inst_count": 1, "obj_id": 20, "scene_id": 2})
    _write_json(root / "test_targets_bop19.json", t19)
    order = rng.permutation(len(t24))
    _write_json(root / "test_targets_bop24.json", [t24[i] for i in order])
    return {"obj_ids": sorted(info), "symmetric_obj_ids": [10, 11, 20], "scene_ids": [2, 3],
            "im_size": [640, 480]}


def _rot_noise(R, deg, rng):
    axis = rng.normal(size=(len(R), 3))
    return rotation_about_axis(axis, np.radians(deg)) @ R


def estimates(root: Path, seed: int = 1, cap_image=(2, 0), n_extra: int = 110) -> list[str]:
    """Result lines (BOP19 CSV, t in mm) for the tree at ``root`` (module docstring)."""
    from u6d_bench.geometry.transforms import orthonormalize

    rng = np.random.default_rng(seed)
    info = json.loads((root / "models" / "models_info.json").read_text())
    rows = []
    in_split = sorted({g["obj_id"] for f in (root / "test").iterdir()
                       for gs in json.loads((f / "scene_gt.json").read_text()).values()
                       for g in gs})
    for folder in sorted((root / "test").iterdir()):
        s = int(folder.name)
        gt = json.loads((folder / "scene_gt.json").read_text())
        for im_key in sorted(gt, key=int):
            im = int(im_key)
            present = {g["obj_id"] for g in gt[im_key]}
            time_s = round(0.2 + 0.01 * im + 0.1 * s, 3)
            for g in gt[im_key]:
                if rng.uniform() < 0.15:
                    continue  # a missing estimate
                R = orthonormalize(np.asarray(g["cam_R_m2c"]).reshape(1, 3, 3))
                t = np.asarray(g["cam_t_m2c"], float)
                d = float(info[str(g["obj_id"])]["diameter"])
                for _ in range(int(rng.integers(1, 4))):
                    deg = rng.choice([0.0, 1.0, 3.0, 8.0, 20.0])
                    Re = _rot_noise(R, deg, rng)[0]
                    te = t + rng.normal(scale=rng.choice([0.5, 0.02 * d, 0.08 * d, 0.3 * d]),
                                        size=3)
                    rows.append((s, im, g["obj_id"], float(rng.choice(SCORES)), Re, te, time_s))
                if g["obj_id"] in (10, 11) and rng.uniform() < 0.5:
                    # the GT under its symmetry: MSSD ~0 with BOP's set
                    m = np.asarray(EGGBOX if g["obj_id"] == 10 else GLUE).reshape(4, 4)
                    Rs = orthonormalize((R[0] @ m[:3, :3])[None])[0]
                    rows.append((s, im, g["obj_id"], 0.9, Rs, R[0] @ m[:3, 3] + t, time_s))
            absent = [o for o in in_split if o not in present]
            if absent:  # an estimate for an object not in the image
                o = absent[0]
                rows.append((s, im, o, 0.7, random_rotations(1, s * 10 + im)[0],
                             np.array([0.0, 0.0, 800.0]), time_s))
            if (s, im) == tuple(cap_image):
                for k in range(n_extra):  # beyond BOP24's 100 per image, ties at the cut
                    o = int(rng.choice(sorted(present)))
                    rows.append((s, im, o, float(rng.choice(SCORES[:2])),
                                 random_rotations(1, 1000 + k)[0],
                                 np.array([rng.uniform(-150, 150), rng.uniform(-100, 100),
                                           rng.uniform(500, 1100)]), time_s))
    rng.shuffle(rows)  # file order matters only among equal scores: make it arbitrary
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for k, (s, im, o, sc, R, t, tm) in enumerate(rows):
        # every other row as many submissions write it: 6 decimals, so R is off
        # orthonormal by ~1e-6 (the toolkit uses it as written; so must the BOP modes)
        fmt = (lambda x: f"{float(x):.6f}") if k % 2 else (lambda x: repr(float(x)))
        lines.append(f"{s},{im},{o},{sc!r},{' '.join(fmt(x) for x in np.ravel(R))},"
                     f"{' '.join(fmt(x) for x in t)},{tm!r}")
    return lines


def synth_estimates(root: Path, seed: int = 2) -> list[str]:
    """Noisy estimates with tied scores for a synthetic tree (every image)."""
    return estimates(root, seed=seed, cap_image=(-1, -1), n_extra=0)
