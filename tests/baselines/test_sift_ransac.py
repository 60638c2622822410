"""sift-ransac on a rendered, textured, cluttered scene from the synthetic generator."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("cv2", reason="sift-ransac needs the [baselines] extra (OpenCV)")
pytest.importorskip("mujoco", reason="the clutter preset needs the physics extra")

from u6d_bench.baselines.sift_ransac import SiftRansac, match_mutual, sphere_directions  # noqa: E402
from u6d_bench.datasets.synth import make_synthetic  # noqa: E402
from u6d_bench.geometry.mesh import box_diagonal, diameter  # noqa: E402
from u6d_bench.records import Frame, ObjectModel  # noqa: E402


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    # GraspNet's 1280x720 (the clutter preset): the tiny presets' 640x480 leaves too few
    # pixels on each object for SIFT.
    root = make_synthetic(tmp_path_factory.mktemp("sift") / "tree", preset="clutter",
                          seed=1, scenes=1, frames=1)
    sdir = root / "test" / "000000"
    gt = json.loads((sdir / "scene_gt.json").read_text())["0"]
    info = json.loads((sdir / "scene_gt_info.json").read_text())["0"]
    cam = json.loads((sdir / "scene_camera.json").read_text())["0"]
    man = json.loads((root / "u6d_synth.json").read_text())
    texture = {o["obj_id"]: o["texture"] for o in man["objects"]}
    rgb = np.asarray(Image.open(sdir / "rgb" / "000000.png"))
    depth = np.asarray(Image.open(sdir / "depth" / "000000.png")).astype(np.float32)
    depth_m = depth * float(cam["depth_scale"]) / 1000.0
    K = np.array(cam["cam_K"]).reshape(3, 3)
    frame = Frame(0, 0, K, rgb.shape[1], rgb.shape[0])
    # The most visible textured object without symmetries (so one pose is right).
    from u6d_bench.datasets.synth.objects import get_object

    k = max((i for i, g in enumerate(gt) if texture[g["obj_id"]] != "uniform"
             and get_object(g["obj_id"]).spec.case == 1),
            key=lambda i: info[i]["visib_fract"])
    oid = gt[k]["obj_id"]
    path = root / "models" / f"obj_{oid:06d}.ply"
    import trimesh

    mesh = trimesh.load(path, process=False)
    v = np.asarray(mesh.vertices) / 1000.0
    obj = ObjectModel(obj_id=oid, name=str(oid), mesh_path=path, units="mm",
                      points=v[:: max(1, len(v) // 2000)], diameter_m=diameter(v),
                      box_diagonal_m=box_diagonal(v))
    R = np.array(gt[k]["cam_R_m2c"]).reshape(3, 3)
    t = np.array(gt[k]["cam_t_m2c"]) / 1000.0
    return frame, rgb, depth_m, obj, (R, t), info[k]["visib_fract"]


def test_pose_of_a_textured_object_in_clutter(scene):
    frame, rgb, depth_m, obj, (R_gt, t_gt), visib = scene
    assert visib > 0.5
    est = SiftRansac(seed=0)
    est.setup({obj.obj_id: obj})
    out = est.estimate(frame, rgb, depth_m, [obj.obj_id])
    assert len(out) == 1
    e = out[0]
    cos = (np.trace(e.R.T @ R_gt) - 1) / 2
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    shift = np.linalg.norm(e.t_m - t_gt)
    assert angle < 10.0 and shift < 0.01, (angle, shift)
    assert 0.0 < e.score <= 1.0
    # Deterministic for a seed.
    again = SiftRansac(seed=0)
    again.setup({obj.obj_id: obj})
    e2 = again.estimate(frame, rgb, depth_m, [obj.obj_id])[0]
    assert np.array_equal(e.R, e2.R) and np.array_equal(e.t_m, e2.t_m)


def test_no_rgb_is_a_clear_error(scene):
    from u6d_bench.errors import U6DError

    frame, _, depth_m, obj, _, _ = scene
    est = SiftRansac(views=4)
    est.setup({obj.obj_id: obj})
    with pytest.raises(U6DError, match="needs the RGB image"):
        est.estimate(frame, None, depth_m, [obj.obj_id])


def test_mutual_ratio_matching_against_brute_force():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(60, 8)).astype(np.float32)
    b = np.concatenate([a[:30] + 0.01 * rng.normal(size=(30, 8)), rng.normal(size=(40, 8))])
    ia, ib, conf = match_mutual(a, b, 0.8)
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    expect = []
    for i in range(len(a)):
        j1, j2 = np.argsort(d[i])[:2]
        if d[i, j1] < 0.8 * d[i, j2] and np.argmin(d[:, j1]) == i:
            expect.append((i, j1))
    assert list(zip(ia.tolist(), ib.tolist())) == expect
    assert len(expect) >= 25 and np.all((conf > 0) & (conf <= 1))


def test_views_cover_the_sphere():
    d = sphere_directions(48)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    # every direction of the sphere is within ~25 degrees of a view
    probe = np.random.default_rng(1).normal(size=(2000, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(probe @ d.T, -1, 1).max(axis=1))).max() < 25
