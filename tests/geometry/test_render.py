"""The CPU depth renderer: numpy and numba paths against a brute-force 3D ray caster,
analytic depths, the pixel-centre rule, clipping, windows and degenerate inputs."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from u6d_bench.errors import U6DError
from u6d_bench.geometry.render import (
    Window,
    depth_to_distance,
    render_depth,
    render_depth_exact,
)

K = np.array([[60.0, 0.0, 31.7], [0.0, 62.0, 23.2], [0.0, 0.0, 1.0]])
W, H = 64, 48


def _meshes():
    rng = np.random.default_rng(3)
    ico = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    bumpy = ico.vertices * (1 + 0.3 * rng.uniform(-1, 1, (len(ico.vertices), 1)))
    return {
        "box": trimesh.creation.box(extents=(0.08, 0.05, 0.03)),
        "torus": trimesh.creation.torus(0.04, 0.015, major_sections=24, minor_sections=12),
        "bumpy": trimesh.Trimesh(bumpy, ico.faces, process=False),
    }


MESHES = _meshes()


def _numba_or_skip():
    pytest.importorskip("numba")


def _poses(n, seed):
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    t = np.column_stack([rng.uniform(-0.03, 0.03, n), rng.uniform(-0.02, 0.02, n),
                         rng.uniform(0.25, 0.4, n)])
    return R, t


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize("fast", [False, True])
def test_raster_equals_ray_casting(name, fast):
    if fast:
        _numba_or_skip()
    m = MESHES[name]
    R, t = _poses(4, seed=len(name))
    for k in range(4):
        ref = render_depth_exact(m.vertices, m.faces, R[k], t[k], K, W, H)
        got = render_depth(m.vertices, m.faces, R[k], t[k], K, W, H, fast=fast)
        assert (ref > 0).sum() > 50
        assert np.array_equal(ref > 0, got > 0)
        assert np.abs(ref - got).max() < 1e-12


def test_numpy_and_numba_agree_on_a_large_image():
    _numba_or_skip()
    m = MESHES["torus"]
    Kb = np.array([[572.4, 0.0, 325.3], [0.0, 573.6, 242.0], [0.0, 0.0, 1.0]])
    R, t = _poses(3, seed=11)
    for k in range(3):
        a = render_depth(m.vertices, m.faces, R[k], t[k], Kb, 640, 480, fast=False)
        b = render_depth(m.vertices, m.faces, R[k], t[k], Kb, 640, 480, fast=True)
        assert (a > 0).sum() > 1000
        assert np.array_equal(a > 0, b > 0) and np.abs(a - b).max() < 1e-12


def test_tilted_plane_depth_is_the_analytic_ray_intersection():
    # A square in the plane z = 0.3 + 0.5 x, large enough to cover the middle pixels.
    V = np.array([[-0.4, -0.4, 0.0], [0.4, -0.4, 0.0], [0.4, 0.4, 0.0], [-0.4, 0.4, 0.0]])
    V[:, 2] = 0.5 * V[:, 0]
    F = np.array([[0, 1, 2], [0, 2, 3]])
    d = render_depth(V, F, np.eye(3), np.array([0, 0, 0.3]), K, W, H, fast=False)
    x = (np.arange(W) + 0.5 - K[0, 2]) / K[0, 0]  # pixel x samples u = x + 0.5
    z = 0.3 / (1 - 0.5 * x)  # z = 0.3 + 0.5 X with X = x z
    mid = d[H // 2]
    assert (mid > 0).all()
    assert np.abs(mid - z).max() < 1e-12


def test_pixel_offset_decides_which_pixels_a_square_covers():
    # The square projects onto u in [10.2, 20.2], v in [5.2, 15.2] (fx = fy, no skew).
    Kc = np.array([[100.0, 0, 0], [0, 100.0, 0], [0, 0, 1]])
    V = np.array([[0.102, 0.052, 1.0], [0.202, 0.052, 1.0], [0.202, 0.152, 1.0],
                  [0.102, 0.152, 1.0]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    # offset 0.5 (OpenGL's, the default): pixel x shows u = x + 0.5 -> x = 10..19;
    # offset 0 (sampling at integer coordinates): x = 11..20.
    for off, first in ((0.5, 10), (0.0, 11)):
        d = render_depth(V, F, np.eye(3), np.zeros(3), Kc, 30, 20, pixel_offset=off, fast=False)
        assert np.array_equal(np.flatnonzero((d > 0).any(axis=0)), np.arange(first, first + 10))
        assert np.array_equal(np.flatnonzero((d > 0).any(axis=1)), np.arange(first - 5, first + 5))
        assert np.allclose(d[d > 0], 1.0, rtol=0, atol=1e-15)


def test_window_is_a_crop_of_the_full_image():
    m = MESHES["bumpy"]
    R, t = _poses(1, seed=5)
    full = render_depth(m.vertices, m.faces, R[0], t[0], K, W, H, fast=False)
    win = Window(17, 9, 30, 25)
    part = render_depth(m.vertices, m.faces, R[0], t[0], K, W, H, window=win, fast=False)
    ref = full[win.slices]
    assert (ref > 0).any() and np.array_equal(part > 0, ref > 0)
    assert np.abs(part - ref).max() < 1e-12  # the window shift only changes rounding


def test_far_and_near_clipping():
    m = MESHES["box"]
    t = np.array([0.0, 0.0, 0.3])
    full = render_depth(m.vertices, m.faces, np.eye(3), t, K, W, H, fast=False)
    far = render_depth(m.vertices, m.faces, np.eye(3), t, K, W, H, far_m=0.28, fast=False)
    assert (full > 0).any() and not (far > 0).any()  # the front face is at z = 0.285
    far2 = render_depth(m.vertices, m.faces, np.eye(3), t, K, W, H, far_m=0.2851, fast=False)
    assert np.array_equal(far2 > 0, full > 0)
    # Behind the camera / straddling the near plane: nothing drawn, no error.
    behind = render_depth(m.vertices, m.faces, np.eye(3), -t, K, W, H, fast=False)
    assert not behind.any()
    # Around the camera: only the face wholly in front of the near plane (z = 0.015) is
    # drawn; the side faces, which reach behind it, are dropped.
    at = render_depth(m.vertices, m.faces, np.eye(3), np.zeros(3), K, W, H, fast=False)
    assert at.all() and np.allclose(at, 0.015, rtol=0, atol=1e-15)


def test_nearest_surface_wins_whatever_the_winding():
    m = MESHES["torus"]
    R, t = _poses(1, seed=8)
    a = render_depth(m.vertices, m.faces, R[0], t[0], K, W, H, fast=False)
    b = render_depth(m.vertices, m.faces[:, ::-1], R[0], t[0], K, W, H, fast=False)
    assert np.array_equal(a > 0, b > 0) and np.abs(a - b).max() < 1e-12


def test_degenerate_inputs():
    m = MESHES["box"]
    t = np.array([0, 0, 0.3])
    assert not render_depth(m.vertices, np.zeros((0, 3), int), np.eye(3), t, K, W, H).any()
    off = render_depth(m.vertices, m.faces, np.eye(3), np.array([5.0, 0, 0.3]), K, W, H)
    assert not off.any()
    flat = np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])  # zero-area triangle
    assert not render_depth(flat, [[0, 1, 2]], np.eye(3), t, K, W, H).any()
    with pytest.raises(U6DError):
        render_depth(m.vertices, m.faces + 1000, np.eye(3), t, K, W, H)
    with pytest.raises(U6DError):
        render_depth(m.vertices[:, :2], m.faces, np.eye(3), t, K, W, H)
    with pytest.raises(U6DError):
        render_depth(m.vertices, m.faces, np.eye(3), t, K, 0, H)
    with pytest.raises(U6DError):
        render_depth(m.vertices, m.faces.astype(float), np.eye(3), t, K, W, H)


def test_distance_image_matches_the_toolkit_formula():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.2, 1.0, (H, W)) * (rng.uniform(size=(H, W)) > 0.3)
    xs, ys = np.meshgrid(np.arange(W), np.arange(H))
    px, py = (xs - K[0, 2]) / K[0, 0], (ys - K[1, 2]) / K[1, 1]
    ref = np.sqrt((px * d) ** 2 + (py * d) ** 2 + d**2)
    assert np.array_equal(depth_to_distance(d, K), ref)
    win = Window(5, 7, 20, 10)
    assert np.array_equal(depth_to_distance(d[win.slices], K, win), ref[win.slices])
