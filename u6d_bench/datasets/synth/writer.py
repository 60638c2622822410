"""Write the BOP layout: models, per-scene JSON, PNG images; byte-for-byte reproducible.

Layout (https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md)::

    <root>/camera.json
    <root>/models/models_info.json, obj_XXXXXX.ply        (mm)
    <root>/<split>/XXXXXX/scene_gt.json, scene_camera.json, scene_gt_info.json
    <root>/<split>/XXXXXX/rgb/XXXXXX.png, depth/XXXXXX.png (uint16, x depth_scale = mm)
    <root>/<split>/XXXXXX/mask/XXXXXX_YYYYYY.png, mask_visib/XXXXXX_YYYYYY.png
    <root>/test_targets_bop19.json                          (test split only)
    <root>/u6d_synth.json                                   (how it was made)
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np

from u6d_bench.datasets.synth.objects import SynthObject, get_object
from u6d_bench.geometry.mesh import diameter

#: Decimals kept in scene_gt.json: rotations, translations (mm). The renderer uses the
#: rounded pose, so the file is the exact ground truth of the images.
R_DECIMALS = 9
T_DECIMALS = 6


def _num(x: float, decimals: int):
    v = round(float(x), decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


def round_pose(R: np.ndarray, t_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose exactly as scene_gt.json will hold it (R; t in metres)."""
    R = np.round(np.asarray(R, dtype=np.float64), R_DECIMALS) + 0.0
    t_mm = np.round(np.asarray(t_m, dtype=np.float64) * 1000.0, T_DECIMALS) + 0.0
    return R, t_mm / 1000.0


def write_json(path: Path, data, *, per_key_lines: bool = True) -> None:
    """Deterministic JSON: sorted keys; one line per top-level key (BOP's style)."""
    if per_key_lines and isinstance(data, dict):

        def order(k):
            return (0, int(k), "") if str(k).isdigit() else (1, 0, str(k))

        keys = sorted(data, key=order)
        lines = [f"  {json.dumps(str(k))}: {json.dumps(data[k], sort_keys=True)}" for k in keys]
        text = "{\n" + ",\n".join(lines) + "\n}\n"
    else:
        text = json.dumps(data, sort_keys=True, indent=2) + "\n"
    path.write_text(text, encoding="utf-8")


def write_png(path: Path, image: np.ndarray) -> None:
    """uint8 (H, W) / (H, W, 3) or uint16 (H, W) PNG, deterministic (fixed zlib level)."""
    from PIL import Image

    # uint16 (H, W) becomes mode "I;16": a 16-bit greyscale PNG.
    Image.fromarray(np.ascontiguousarray(image)).save(path, format="PNG", compress_level=1)


def gt_entry(obj_id: int, R: np.ndarray, t_m: np.ndarray) -> dict:
    """One scene_gt.json instance (mm)."""
    return {
        "cam_R_m2c": [_num(v, R_DECIMALS) for v in np.asarray(R).reshape(-1)],
        "cam_t_m2c": [_num(v * 1000.0, T_DECIMALS) for v in np.asarray(t_m).reshape(-1)],
        "obj_id": int(obj_id),
    }


def camera_entry(K: np.ndarray, depth_scale: float, R_w2c: np.ndarray, t_w2c: np.ndarray) -> dict:
    """One scene_camera.json image: cam_K, depth_scale and the world -> camera pose (mm)."""
    return {
        "cam_K": [_num(v, 9) for v in np.asarray(K).reshape(-1)],
        "cam_R_w2c": [_num(v, R_DECIMALS) for v in np.asarray(R_w2c).reshape(-1)],
        "cam_t_w2c": [_num(v * 1000.0, T_DECIMALS) for v in np.asarray(t_w2c).reshape(-1)],
        "depth_scale": depth_scale,
    }


def _bbox(mask: np.ndarray) -> list[int]:
    """BOP bbox [x, y, w, h] of a boolean mask; [-1, -1, -1, -1] when empty."""
    ys = np.flatnonzero(mask.any(axis=1))
    xs = np.flatnonzero(mask.any(axis=0))
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs[0]), int(ys[0]), int(xs[-1] - xs[0] + 1), int(ys[-1] - ys[0] + 1)]


def gt_info_entry(full: np.ndarray, visib: np.ndarray, depth_valid: np.ndarray) -> dict:
    """One scene_gt_info.json instance, BOP's definitions.

    ``px_count_all``: pixels of the object's unoccluded silhouette; ``px_count_valid``:
    of those, the ones with a depth measurement; ``px_count_visib``: visible pixels;
    ``visib_fract`` = visib / all (0 when the object is outside the image).
    """
    n_all = int(full.sum())
    n_visib = int(visib.sum())
    return {
        "bbox_obj": _bbox(full),
        "bbox_visib": _bbox(visib),
        "px_count_all": n_all,
        "px_count_valid": int((full & depth_valid).sum()),
        "px_count_visib": n_visib,
        "visib_fract": _num(n_visib / n_all if n_all else 0.0, 6),
    }


def model_vertices_mm(obj: SynthObject) -> np.ndarray:
    """The model's vertices exactly as the PLY stores them (float32 mm)."""
    return (np.asarray(obj.mesh.vertices) * 1000.0).astype(np.float32)


@cache
def _diameter_mm(obj_id: int) -> float:
    """Largest vertex-pair distance of the written model (BOP's definition), mm."""
    return diameter(model_vertices_mm(get_object(obj_id)).astype(np.float64))


def write_models(models_dir: Path, objects: dict[int, SynthObject],
                 textured: dict[int, tuple] | None = None) -> dict:
    """Write ``obj_XXXXXX.ply`` (mm, binary, normals and colour) and ``models_info.json``.

    ``textured`` (obj_id -> (vertices (V, 3) mm float32, faces, albedo (V, 3) in [0, 1]))
    replaces an object's mesh by a finer one of the same surface with a textured
    appearance in its vertex colours; the others get their uniform colour.

    Returns the models_info content.
    """
    import trimesh

    models_dir.mkdir(parents=True, exist_ok=True)
    info = {}
    for oid, obj in sorted(objects.items()):
        v, faces = model_vertices_mm(obj), obj.mesh.faces
        if textured is not None and oid in textured:
            v, faces, albedo = textured[oid]
        mesh = trimesh.Trimesh(v.astype(np.float64), faces, process=False)
        if textured is not None and oid in textured:
            rgb = np.rint(np.clip(albedo, 0, 1) * 255).astype(np.uint8)
            mesh.visual.vertex_colors = np.column_stack([rgb, np.full(len(v), 255, np.uint8)])
        else:
            rgb = np.rint(obj.color * 255).astype(np.uint8)
            mesh.visual.vertex_colors = np.tile(np.append(rgb, 255), (len(v), 1))
        data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=True)
        (models_dir / f"obj_{oid:06d}.ply").write_bytes(data)
        lo, hi = v.min(axis=0).astype(np.float64), v.max(axis=0).astype(np.float64)
        entry = {
            "name": obj.name,  # an extension BOP tools ignore; our BOP loader reads it
            "diameter": _num(_diameter_mm(oid), 6),
            "min_x": _num(lo[0], 6),
            "min_y": _num(lo[1], 6),
            "min_z": _num(lo[2], 6),
            "size_x": _num(hi[0] - lo[0], 6),
            "size_y": _num(hi[1] - lo[1], 6),
            "size_z": _num(hi[2] - lo[2], 6),
        }
        entry.update(obj.spec.to_bop())
        info[str(oid)] = entry
    write_json(models_dir / "models_info.json", info)
    return info
