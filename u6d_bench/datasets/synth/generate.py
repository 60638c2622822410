"""``make_synthetic``: generate the synthetic benchmark as a BOP-layout tree."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from u6d_bench import __version__
from u6d_bench.datasets.synth import layout as _layout
from u6d_bench.datasets.synth import writer as _w
from u6d_bench.datasets.synth.noise import apply_depth_noise, apply_rgb_noise, get_sensor
from u6d_bench.datasets.synth.objects import get_object, load_objects, object_ids
from u6d_bench.datasets.synth.presets import Preset, camera_for, get_preset
from u6d_bench.datasets.synth.render import Camera, render
from u6d_bench.datasets.synth.shading import shade
from u6d_bench.datasets.synth.textures import albedo_at, texture_for
from u6d_bench.errors import U6DError

FORMAT = "u6d-synth/1"
MANIFEST = "u6d_synth.json"
#: depth PNG value x DEPTH_SCALE = millimetres (0.1 mm steps, up to 6.55 m).
DEPTH_SCALE = 0.1
#: BOP19's rule for test targets: instances at least this visible.
MIN_TARGET_VISIB = 0.1
#: Split folder per object set: the training objects make a training split.
SPLIT_OF_SET = {"train": "train", "novel": "test", "all": "test"}
_TABLE_COLORS = np.array(
    [[0.62, 0.46, 0.30], [0.72, 0.58, 0.42], [0.50, 0.50, 0.52], [0.78, 0.76, 0.72]]
)


@dataclass(frozen=True, eq=False)
class _RenderMesh:
    vertices: np.ndarray  # (V, 3) metres, exactly the written PLY's
    faces: np.ndarray
    normals: np.ndarray


@cache
def _render_mesh(obj_id: int) -> _RenderMesh:
    """The written model (float32 mm) with vertices split at sharp edges for shading."""
    import trimesh

    obj = get_object(obj_id)
    v = _w.model_vertices_mm(obj).astype(np.float64) / 1000.0
    smooth = trimesh.Trimesh(v, obj.mesh.faces, process=False).smooth_shaded
    return _RenderMesh(
        np.asarray(smooth.vertices, dtype=np.float64),
        np.asarray(smooth.faces, dtype=np.int64),
        np.asarray(smooth.vertex_normals, dtype=np.float64),
    )


def _prepare_out_dir(out_dir: Path) -> None:
    if out_dir.exists():
        if not out_dir.is_dir():
            raise U6DError(
                "output path exists and is not a folder",
                path=out_dir,
                hint="give a new or empty folder.",
            )
        if any(out_dir.iterdir()) and not (out_dir / MANIFEST).is_file():
            raise U6DError(
                "output folder is not empty and holds no earlier synthetic tree",
                path=out_dir,
                hint=f"give a new or empty folder (a folder with {MANIFEST} is replaced).",
            )
    parent = out_dir.parent
    if not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise U6DError(
                f"cannot create the output folder: {e.strerror}",
                path=parent,
                hint="choose a writable location.",
            ) from None
    if not os.access(parent, os.W_OK):
        raise U6DError(
            "output location is not writable", path=parent, hint="choose a writable folder with -o."
        )


def make_synthetic(
    out_dir: str | Path,
    *,
    preset: str = "tiny",
    seed: int = 0,
    object_set: str = "novel",
    camera: str = "realsense",
    noise: bool = True,
    scenes: int | None = None,
    frames: int | None = None,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
    layout: str = "auto",
) -> Path:
    """Generate the synthetic benchmark (RGB-D frames with exact GT) as a BOP tree.

    Parameters
    ----------
    out_dir : str or Path
        A new or empty folder, or an earlier synthetic tree (replaced). Written into a
        temporary sibling and renamed at the end, so a failure leaves nothing half-made.
    preset : str
        "tiny" (the default benchmark: 3 scenes x 4 frames, 640x480), "small" or
        "medium" (1280x720); see :data:`~u6d_bench.datasets.synth.presets.PRESETS`.
    seed : int
        Same seed, same arguments -> identical bytes.
    object_set : str
        "novel" (unseen test objects, default), "train", "all", or "procedural:N" (N
        procedural training shapes, :mod:`~u6d_bench.datasets.synth.shapes`; a train split).
    camera : str
        "realsense" or "kinect": GraspNet's intrinsics and that sensor's noise model.
    noise : bool
        Apply the sensor model (False: perfect depth and noiseless colour).
    scenes, frames : int, optional
        Override the preset's number of scenes / frames per scene.
    workers : int
        Scenes rendered in parallel processes (the bytes do not depend on it).
    progress : callable, optional
        Called with a short line after each scene.
    layout : str
        "auto" (the preset's layout; a "pile" preset falls back to "packed" without
        MuJoCo, with a warning), "pile", "packed" or "rules" (see :func:`layout_engine`).

    Returns
    -------
    Path
        ``out_dir``, holding the tree.
    """
    pre = get_preset(preset)
    sensor = get_sensor(camera)
    cam = camera_for(camera, pre.size)
    object_ids(object_set)  # a clear error for an unknown set
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise U6DError(f"seed must be a non-negative integer, got {seed!r}")
    n_scenes = pre.scenes if scenes is None else int(scenes)
    n_frames = pre.frames if frames is None else int(frames)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise U6DError(f"workers must be a positive integer, got {workers!r}")
    if n_scenes < 1 or n_frames < 1:
        raise U6DError(f"need at least one scene and one frame, got {n_scenes} x {n_frames}")
    # Absolute, so that "." or "sub/.." still puts the temporary folder beside the tree.
    out_dir = Path(out_dir).resolve()
    _prepare_out_dir(out_dir)
    engine = layout_engine(pre, layout)
    if layout == "auto" and engine != pre.layout:
        import warnings

        warnings.warn(
            f"preset {pre.name} settles its piles with MuJoCo, which is not installed: "
            f"using the rule-based '{engine}' layout instead (objects touch but do not "
            'lean or stack; pip install "u6d-bench[physics]" for real piles)', stacklevel=2)

    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    except OSError as e:
        raise U6DError(
            f"cannot write to the output location: {e.strerror}",
            path=out_dir.parent,
            hint="choose a writable folder with -o.",
        ) from None
    try:
        tmp.chmod(0o755)  # mkdtemp makes it private; the tree is meant to be shared
        _generate(
            tmp,
            pre,
            int(seed),
            object_set,
            camera,
            cam,
            sensor if noise else None,
            n_scenes,
            n_frames,
            int(workers),
            progress,
            engine,
        )
        if out_dir.exists():
            shutil.rmtree(out_dir)
        tmp.rename(out_dir)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise U6DError(
            f"cannot write the synthetic tree: {e}",
            path=out_dir,
            hint="check free space and permissions.",
        ) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _table_xy(r, rays: np.ndarray, R_w2c: np.ndarray, t_w2c: np.ndarray) -> np.ndarray:
    """World xy (P, 2) of the table pixels (``label == len(meshes)``), row-major order."""
    tab = r.label == len(r.silhouettes)
    pts_c = rays[tab] * r.depth[tab][:, None]
    return (pts_c - t_w2c) @ R_w2c[:, :2]  # x_w = R^T (x_c - t)


def layout_engine(pre: Preset, layout: str = "auto") -> str:
    """How scenes of ``pre`` are laid out: "rules", "pile" (MuJoCo) or "packed".

    ``layout`` "auto" takes the preset's choice, falling back from "pile" to "packed"
    where MuJoCo is not installed; "pile" requires MuJoCo; "rules"/"packed" force those.
    """
    from u6d_bench.datasets.synth.physics import engine_version

    if layout not in ("auto", "pile", "packed", "rules"):
        raise U6DError(f"unknown layout {layout!r}", hint="use auto, pile, packed or rules.")
    if layout == "auto":
        layout = pre.layout
        if layout == "pile" and engine_version() is None:
            return "packed"
    return layout


def _place(pre: Preset, chosen: list[int], rng, layout: str):
    if layout == "pile":
        from u6d_bench.datasets.synth.physics import settle_pile

        return settle_pile(chosen, rng)
    if layout == "packed":
        return _layout.place_objects(chosen, rng, gap_m=0.0, fill=0.65)
    return _layout.place_objects(chosen, rng)


def _layout_label(engine: str) -> str:
    from u6d_bench.datasets.synth.physics import engine_version

    return f"pile ({engine_version()})" if engine == "pile" else engine


def _textured_model(obj) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The written model of a textured object: vertices (mm, float32), faces, colours.

    Vertex colours can only hold a texture as fine as the mesh, so the model is
    subdivided (edge midpoints: the surface, its extremes and so the diameter and the box
    are unchanged) until its edges are a fifth of the texture's scale.
    """
    import trimesh

    tex = _texture(obj)
    v = _w.model_vertices_mm(obj).astype(np.float64)
    f = np.asarray(obj.mesh.faces)
    if tex.kind != "uniform":
        v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=1000.0 * tex.scale_m / 5.0,
                                                 max_iter=6)
    v = v.astype(np.float32)
    return v, f, albedo_at(tex, obj.spec, v.astype(np.float64) / 1000.0, seed=obj.obj_id)


@cache
def _texture(obj):
    return texture_for(obj.obj_id, obj.color, obj.spec)


def _object_albedo(r, rays, poses, textures, objs) -> np.ndarray:
    """Per-pixel albedo (H, W, 3) of the textured objects (0 elsewhere)."""
    out = np.zeros(r.label.shape + (3,), dtype=np.float32)
    for k, ((R, t), tex, obj) in enumerate(zip(poses, textures, objs)):
        pix = r.label == k
        if not pix.any():
            continue
        pts_c = rays[pix] * r.depth[pix][:, None]
        out[pix] = albedo_at(tex, obj.spec, (pts_c - t) @ R, seed=obj.obj_id)
    return out


def _write_scene(root: Path, scene_id: int, job: dict) -> tuple[list, dict, str]:
    """Render and write one scene; returns its test targets, summary and a progress line.

    Draws only from the streams ``(seed, scene_id)`` and ``(seed, scene_id, im_id, 1)``,
    so scenes can be made in any order or process with identical bytes.
    """
    pre, seed, split, cam = job["preset"], job["seed"], job["split"], job["camera"]
    sensor, n_frames, ids = job["sensor"], job["frames"], job["ids"]
    objects = {oid: get_object(oid) for oid in ids}
    meshes = {oid: _render_mesh(oid) for oid in ids}
    K = cam.K
    rays = cam.pixel_rays()
    targets = []
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, scene_id])
    lo, hi = pre.objects
    n_obj = min(int(rng.integers(lo, hi + 1)), len(ids))
    chosen = sorted(int(i) for i in rng.choice(ids, size=n_obj, replace=False))
    placements, region = _place(pre, chosen, rng, job["layout"])
    el = np.radians(rng.uniform(35.0, 75.0))
    az = rng.uniform(0.0, 2.0 * np.pi)
    light_w = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    table_base = np.clip(
        _TABLE_COLORS[rng.integers(len(_TABLE_COLORS))] * rng.uniform(0.9, 1.1), 0, 1
    )
    R_w2c, t_w2c = _layout.hemisphere_cameras(
        n_frames, rng, region_radius_m=region, K=K, width=cam.width, height=cam.height
    )
    sdir = root / split / f"{scene_id:06d}"
    for sub in ("rgb", "depth", "mask", "mask_visib"):
        (sdir / sub).mkdir(parents=True, exist_ok=True)
    scene_gt, scene_cam, scene_info = {}, {}, {}
    albedos = np.array([objects[p.obj_id].color for p in placements])
    textures = [_texture(objects[p.obj_id]) for p in placements] if pre.textured else None
    for im_id in range(n_frames):
        Rc, tc = R_w2c[im_id], t_w2c[im_id]
        frame_rng = np.random.default_rng([seed, scene_id, im_id, 1])
        gts, draw, poses = [], [], []
        for p in placements:
            R, t = _w.round_pose(Rc @ p.R, Rc @ p.t + tc)
            gts.append(_w.gt_entry(p.obj_id, R, t))
            poses.append((R, t))
            m = meshes[p.obj_id]
            draw.append((m.vertices @ R.T + t, m.faces, m.normals @ R.T))
        n_c = Rc[:, 2]  # world z (the table normal) in the camera frame
        r = render(draw, cam, plane=(n_c, float(n_c @ tc)))
        depth = r.depth
        if sensor is not None:
            depth = apply_depth_noise(depth, r.normal, K, sensor, frame_rng)
        albedo_img = None
        if textures is not None:
            albedo_img = _object_albedo(r, rays, poses, textures, [objects[p.obj_id] for p in
                                                                   placements])
        rgb = shade(
            r.label, r.normal, albedos, _table_xy(r, rays, Rc, tc), table_base, Rc @ light_w,
            albedo_img,
        )
        if sensor is not None:
            rgb8 = apply_rgb_noise(rgb, sensor, frame_rng)
        else:
            rgb8 = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
        d = np.rint(depth * 1000.0 / DEPTH_SCALE)
        d16 = np.where((d > 0) & (d <= 65535), d, 0).astype(np.uint16)
        _w.write_png(sdir / "rgb" / f"{im_id:06d}.png", rgb8)
        _w.write_png(sdir / "depth" / f"{im_id:06d}.png", d16)
        infos = []
        for k in range(len(placements)):
            full, visib = r.silhouettes[k], r.label == k
            _w.write_png(sdir / "mask" / f"{im_id:06d}_{k:06d}.png", full.astype(np.uint8) * 255)
            _w.write_png(
                sdir / "mask_visib" / f"{im_id:06d}_{k:06d}.png", visib.astype(np.uint8) * 255
            )
            info = _w.gt_info_entry(full, visib, d16 > 0)
            infos.append(info)
            if info["visib_fract"] >= MIN_TARGET_VISIB and split == "test":
                targets.append(
                    {
                        "im_id": im_id,
                        "inst_count": 1,
                        "obj_id": placements[k].obj_id,
                        "scene_id": scene_id,
                    }
                )
        scene_gt[str(im_id)] = gts
        scene_cam[str(im_id)] = _w.camera_entry(K, DEPTH_SCALE, Rc, tc)
        scene_info[str(im_id)] = infos
    _w.write_json(sdir / "scene_gt.json", scene_gt)
    _w.write_json(sdir / "scene_camera.json", scene_cam)
    _w.write_json(sdir / "scene_gt_info.json", scene_info)
    summary = {"scene_id": scene_id, "obj_ids": chosen, "region_radius_m": _w._num(region, 6)}
    line = f"{n_frames} frames, {n_obj} objects, {time.perf_counter() - t0:.1f} s"
    return targets, summary, line


def _generate(
    root,
    pre: Preset,
    seed,
    object_set,
    camera_name,
    cam: Camera,
    sensor,
    n_scenes,
    n_frames,
    workers,
    progress,
    engine,
) -> None:
    objects = load_objects(object_set)
    ids = sorted(objects)
    split = SPLIT_OF_SET.get(object_set, "train")  # procedural:N is a training set
    textured = {oid: _textured_model(o) for oid, o in objects.items()} if pre.textured else None
    models_info = _w.write_models(root / "models", objects, textured=textured)
    K = cam.K
    _w.write_json(
        root / "camera.json",
        {
            "cx": float(K[0, 2]),
            "cy": float(K[1, 2]),
            "depth_scale": DEPTH_SCALE,
            "fx": float(K[0, 0]),
            "fy": float(K[1, 1]),
            "height": cam.height,
            "width": cam.width,
        },
        per_key_lines=False,
    )
    job = {
        "preset": pre,
        "seed": seed,
        "split": split,
        "camera": cam,
        "sensor": sensor,
        "frames": n_frames,
        "ids": ids,
        "layout": engine,
    }
    results = []
    if workers <= 1 or n_scenes == 1:
        for scene_id in range(n_scenes):
            results.append(_write_scene(root, scene_id, job))
            if progress is not None:
                progress(f"scene {scene_id + 1}/{n_scenes}: {results[-1][2]}")
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(workers, n_scenes)) as pool:
            futures = [pool.submit(_write_scene, root, i, job) for i in range(n_scenes)]
            for scene_id, fut in enumerate(futures):
                results.append(fut.result())
                if progress is not None:
                    progress(f"scene {scene_id + 1}/{n_scenes}: {results[-1][2]}")
    targets = [t for r in results for t in r[0]]
    scene_summaries = [r[1] for r in results]
    if split == "test":
        targets.sort(key=lambda e: (e["scene_id"], e["im_id"], e["obj_id"]))
        _w.write_json(root / "test_targets_bop19.json", targets, per_key_lines=False)

    manifest = {
        "format": FORMAT,
        "generator": f"u6d-bench {__version__}",
        "preset": pre.name,
        "preset_params": pre.to_dict(),
        "layout": _layout_label(engine),
        "scenes": n_scenes,
        "frames_per_scene": n_frames,
        "seed": seed,
        "object_set": object_set,
        "split": split,
        "camera": camera_name,
        "width": cam.width,
        "height": cam.height,
        "cam_K": [float(v) for v in K.reshape(-1)],
        "depth_scale": DEPTH_SCALE,
        "noise": None if sensor is None else sensor.to_dict(),
        "units": {"models": "mm", "scene_gt.cam_t_m2c": "mm", "depth": "value x depth_scale = mm"},
        "objects": [
            {
                "obj_id": oid,
                "name": objects[oid].name,
                "split": objects[oid].split,
                "kind": objects[oid].kind,
                "source": objects[oid].source,
                "symmetry": objects[oid].spec.group_name,
                "texture": _texture(objects[oid]).kind if pre.textured else "uniform",
                "diameter_mm": models_info[str(oid)]["diameter"],
            }
            for oid in ids
        ],
        "scene_objects": scene_summaries,
    }
    _w.write_json(root / MANIFEST, manifest, per_key_lines=False)
