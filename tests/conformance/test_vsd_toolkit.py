"""VSD and its renderer against the BOP toolkit's own code (vispy on headless Mesa).

What is asserted (stated in docs/evaluation.md):

- depth: where both render a surface, ours differs from the toolkit's vispy depth by at
  most one step of its 16-bit depth buffer over the model's bounding-box depth range,
  ``q(z) = z^2 (f - n) / (f n (2^16 - 1))`` (~1e-6 m at 0.35 m for a 0.1 m object), or
  1e-6 m if that is larger; with that buffer's rounding emulated, 99% of the pixels agree
  to 1e-7 m. Pixels next to a silhouette or a depth discontinuity are exempt;
- silhouettes: they differ only on edge pixels (next to our silhouette's boundary);
- VSD: the toolkit's ``pose_error.vsd`` given our depth renderings equals ours to
  1e-12; with its own vispy renderings, it differs from ours by at most the pixels where
  the two silhouettes differ, over the visible union.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy import ndimage
from scipy.spatial.transform import Rotation

from u6d_bench.geometry.render import depth_to_distance, render_depth
from u6d_bench.metrics.vsd import BOP19_TAUS, visibility_masks, vsd

W, H = 320, 240
K = np.array([[286.2, 0.0, 162.65], [0.0, 286.8, 121.0], [0.0, 0.0, 1.0]])


def _meshes_mm():
    rng = np.random.default_rng(7)
    ico = trimesh.creation.icosphere(subdivisions=3, radius=45.0)
    bumpy = ico.vertices * (1 + 0.25 * rng.uniform(-1, 1, (len(ico.vertices), 1)))
    return {
        1: trimesh.creation.torus(40.0, 14.0, major_sections=32, minor_sections=16),
        2: trimesh.Trimesh(bumpy, ico.faces, process=False),
        3: trimesh.creation.box(extents=(80.0, 50.0, 30.0)),
    }


def _write_ply(path, V, F):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x",
             "property float y", "property float z", f"element face {len(F)}",
             "property list uchar int vertex_indices", "end_header"]
    lines += [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in V]
    lines += [f"3 {a} {b} {c}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return np.array([[float(f"{c:.6f}") for c in v] for v in V])  # as the file says


_TOOLKIT_RENDER = """
import os
os.environ.setdefault("EGL_PLATFORM", "surfaceless")
from bop_toolkit_lib import pose_error
from bop_toolkit_lib.rendering import renderer
ren = renderer.create_renderer(int(inp["W"]), int(inp["H"]), inp["renderer"], mode="depth")
for oid, path in inp["models"].items():
    ren.add_object(int(oid), path)
K = inp["K"]
fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
deps = [ren.render_object(int(o), R, t, fx, fy, cx, cy)["depth"]
        for o, R, t in zip(inp["obj"], inp["R"], inp["t"])]
out["depth"] = np.array(deps)

class Given:  # a renderer that returns the depth images it was handed (u6d-bench's)
    def __init__(self, images):
        self.images = list(images)
    def render_object(self, *a, **k):
        return {"depth": self.images.pop(0)}

taus = list(np.arange(0.05, 0.51, 0.05))
e_vis, e_given = [], []
for k in range(len(inp["pairs"])):
    i_e, i_g = (int(x) for x in inp["pairs"][k])
    args = (inp["R"][i_e], inp["t"][i_e], inp["R"][i_g], inp["t"][i_g], inp["test"][k], K,
            15.0, taus, True, float(inp["diam"][k]))
    e_vis.append(pose_error.vsd(*args, ren, int(inp["obj"][i_g]), "step"))
    given = Given([inp["ours"][2 * k], inp["ours"][2 * k + 1]])
    e_given.append(pose_error.vsd(*args, given, int(inp["obj"][i_g]), "step"))
out["vsd_vispy"] = np.array(e_vis)
out["vsd_given"] = np.array(e_given)
"""


#: Distances this close to a threshold may be decided either way by the toolkit's
#: 16-bit depth buffer (a step is ~1-2e-6 m here; two renderings differ by two).
MARGIN_M = 1e-5


def _quantum(V_mm, R, t_mm, z):
    lo, hi = V_mm.min(0), V_mm.max(0)
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                        for c in (lo[2], hi[2])])
    cz = (corners @ R[2] + t_mm[2]) / 1000.0
    n, f = cz.min(), cz.max()
    return z**2 * (f - n) / (f * n * 65535.0), n, f


def _emulate_16bit(z, n, f):
    with np.errstate(divide="ignore", invalid="ignore"):
        zw = f * (z - n) / ((f - n) * z)
    q = np.round(zw * 65535.0) / 65535.0
    return n * f / (q * (n - f) + f)


_PROBE = """
from bop_toolkit_lib.rendering import renderer
ren = renderer.create_renderer(8, 8, inp["renderer"], mode="depth")
out["ok"] = 1
"""


def _working_renderer(bop_toolkit) -> str:
    """'vispy' (headless Mesa EGL), else the toolkit's 'python' renderer; skip, saying
    why, when neither starts."""
    why = {}
    for name in ("vispy", "python"):
        try:
            bop_toolkit.call(_PROBE, renderer=name, timeout=300)
            return name
        except RuntimeError as e:
            why[name] = str(e).strip().splitlines()[-1][:300]
    pytest.skip(f"no toolkit renderer runs here: {why}")


@pytest.fixture(scope="module")
def case(bop_toolkit, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("vsd-models")
    meshes = _meshes_mm()
    V_mm, models = {}, {}
    for oid, m in meshes.items():
        V_mm[oid] = _write_ply(tmp / f"obj_{oid:06d}.ply", m.vertices, m.faces)
        models[str(oid)] = str(tmp / f"obj_{oid:06d}.ply")
    rng = np.random.default_rng(0)
    obj, Rs, ts = [], [], []
    pairs = []
    for oid in meshes:
        for _ in range(3):  # GT pose, then two estimates of it (one near, one further)
            R_g = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
            t_g = np.array([rng.uniform(-40, 40), rng.uniform(-30, 30), rng.uniform(320, 420)])
            obj.append(oid), Rs.append(R_g), ts.append(t_g)
            i_g = len(obj) - 1
            for sigma in (0.05, 0.3):
                R_e = Rotation.from_rotvec(rng.normal(0, sigma, 3)).as_matrix() @ R_g
                t_e = t_g + rng.normal(0, 60 * sigma, 3)
                obj.append(oid), Rs.append(R_e), ts.append(t_e)
                pairs.append((len(obj) - 1, i_g))
    Rs, ts = np.array(Rs), np.array(ts)
    faces = {oid: np.asarray(m.faces) for oid, m in meshes.items()}
    ours = np.array([render_depth(V_mm[o] / 1000, faces[o], R, t / 1000, K, W, H)
                     for o, R, t in zip(obj, Rs, ts)])
    tests, ours_pairs, diam = [], [], []
    for i_e, i_g in pairs:
        d_g = ours[i_g]
        test = np.where(d_g > 0, d_g, 0.5)
        test[: H // 3, : W // 3] = 0.25  # an occluder
        test[rng.uniform(size=(H, W)) < 0.05] = 0.0  # missing depth
        tests.append(test)
        ours_pairs += [ours[i_e], ours[i_g]]
        diam.append(float(trimesh.Trimesh(V_mm[obj[i_g]], faces[obj[i_g]]).bounding_sphere
                          .primitive.radius * 2))
    tk = bop_toolkit.call(
        _TOOLKIT_RENDER, W=W, H=H, renderer=_working_renderer(bop_toolkit), models=models, K=K,
        obj=np.array(obj), R=Rs, t=ts.reshape(-1, 3, 1), pairs=np.array(pairs),
        test=(np.array(tests) * 1000).astype(np.float32),
        ours=(np.array(ours_pairs) * 1000).astype(np.float32), diam=np.array(diam),
        timeout=900)
    return dict(V_mm=V_mm, faces=faces, obj=obj, R=Rs, t=ts, ours=ours, pairs=pairs,
                tests=tests, diam=diam, tk=tk)


def _edge(mask_a, mask_b, depth):
    """Pixels next to a silhouette edge or a depth jump (> 2 mm) of either image."""
    sil = ndimage.binary_dilation(mask_a ^ ndimage.binary_erosion(mask_a), iterations=1)
    sil |= ndimage.binary_dilation(mask_b ^ ndimage.binary_erosion(mask_b), iterations=1)
    d = np.where(depth > 0, depth, np.nan)
    hi = ndimage.maximum_filter(np.nan_to_num(d, nan=-1.0), 3)
    lo = ndimage.minimum_filter(np.nan_to_num(d, nan=1e9), 3)
    return sil | ((hi - lo) > 0.002)


def test_depth_equals_vispy_within_its_depth_buffer_step(case):
    tk_depth = case["tk"]["depth"].astype(np.float64) / 1000.0
    for k, (o, R, t) in enumerate(zip(case["obj"], case["R"], case["t"])):
        ours, theirs = case["ours"][k], tk_depth[k]
        a, b = ours > 0, theirs > 0
        both = a & b
        assert both.sum() > 500
        edge = _edge(a, b, ours)
        # silhouettes differ only on edge pixels
        assert not ((a ^ b) & ~edge).any(), k
        q, n, f = _quantum(case["V_mm"][o], R, t, ours)
        tol = np.maximum(1e-6, 1.05 * q)
        err = np.abs(ours - theirs)
        inner = both & ~edge
        assert (err[inner] <= tol[inner]).all(), (k, err[inner].max(), tol[inner].max())
        emulated = np.abs(_emulate_16bit(ours, n, f) - theirs)[inner]
        assert np.mean(emulated <= 1e-7) >= 0.99, k


def test_vsd_equals_the_toolkit(case):
    tk = case["tk"]
    tk_depth = tk["depth"].astype(np.float64) / 1000.0
    worst = 0.0
    for k, (i_e, i_g) in enumerate(case["pairs"]):
        o = case["obj"][i_g]
        V, F = case["V_mm"][o] / 1000.0, case["faces"][o]
        ours = vsd(case["R"][i_e], case["t"][i_e] / 1000, case["R"][i_g], case["t"][i_g] / 1000,
                   case["tests"][k].astype(np.float32).astype(np.float64), K, V, F,
                   diameter_m=case["diam"][k] / 1000.0, delta_m=0.015)
        # The same depth images: the same numbers.
        assert np.abs(ours - tk["vsd_given"][k]).max() < 1e-12, k
        # Vispy's own renderings: only pixels the two renderers can decide differently
        # may count: where the silhouettes differ, and where a rendered distance is
        # within MARGIN_M (several depth-buffer steps) of a visibility or cost threshold.
        d_e, d_g = case["ours"][i_e], case["ours"][i_g]
        n_diff = ((d_e > 0) ^ (tk_depth[i_e] > 0)).sum() + ((d_g > 0) ^ (tk_depth[i_g] > 0)).sum()
        test = case["tests"][k].astype(np.float32).astype(np.float64)
        dt, dg, de = (depth_to_distance(d, K) for d in (test, d_g, d_e))
        vg, ve = visibility_masks(dt, dg, de, 0.015)
        union = int((vg | ve).sum())  # the visible union VSD divides by
        near = (np.abs(dg - dt - 0.015) < MARGIN_M) | (np.abs(de - dt - 0.015) < MARGIN_M)
        rel = np.abs(dg - de) * 1000.0 / case["diam"][k]
        near |= (np.abs(rel[..., None] - np.array(BOP19_TAUS)) < MARGIN_M * 1000.0
                 / case["diam"][k]).any(-1)
        n_near = int((near & (vg | ve)).sum())
        n = n_diff + n_near
        # e = a / u; n pixels more or less change a and u by at most n each
        bound = n / max(union - n, 1) + 1e-12
        assert np.abs(ours - tk["vsd_vispy"][k]).max() <= bound, (k, ours, tk["vsd_vispy"][k])
        worst = max(worst, float(np.abs(ours - tk["vsd_vispy"][k]).max()))
    assert worst < 0.01  # a few edge pixels of a visible surface of thousands
    assert len(case["pairs"]) == 18 and 0 < np.mean(tk["vsd_vispy"]) < 1
    assert len(BOP19_TAUS) == tk["vsd_vispy"].shape[1]
