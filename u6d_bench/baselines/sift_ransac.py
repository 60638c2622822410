"""``sift-ransac``: 2D feature matching in the paper's SuperGlue + RANSAC slot (``[baselines]``).

The paper matches the scene's RGB against rendered views of the object with SuperGlue
and solves the pose from the matches with RANSAC. SuperGlue's weights cannot be shipped
(their licence forbids redistribution and nothing may be downloaded at run time), so SIFT
(Lowe 2004, OpenCV's implementation) with Lowe's ratio test and a mutual check stands in:
a classical matcher, weaker under large viewpoint and lighting changes, unaffected by
training data.

Setup: each object's mesh (with its vertex colours) is rendered by the package's own CPU
renderer from ``views`` viewpoints on a sphere (colour with a head-light, and depth);
SIFT keypoints on each template are lifted to model-frame points with the template's
depth. Per frame: SIFT on the scene's RGB, each keypoint lifted to a camera-frame point
with the scene's depth; per object, matches against every template (ratio test, mutual
check), the ``top_templates`` views with the most matches pooled, PROSAC over the 3D-3D
matches ordered by their ratio (:func:`~u6d_bench.baselines.prosac.prosac`, seeded), a
least-squares refit on the inliers, and the score of the other baselines (visible
inlier ratio, discounted when few matches support the pose).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from u6d_bench.baselines.base import Estimator
from u6d_bench.baselines.dbscan_icp import assign
from u6d_bench.baselines.model import model_clouds
from u6d_bench.baselines.prosac import prosac
from u6d_bench.baselines.scene import visible_inlier_ratio
from u6d_bench.errors import U6DError
from u6d_bench.geometry.registration import kabsch
from u6d_bench.records import Estimate, Frame, ObjectModel


def _cv2():
    try:
        import cv2
    except ImportError as e:
        raise U6DError(f"sift-ransac needs OpenCV ({e})",
                       hint="pip install 'u6d-bench[baselines]'") from None
    return cv2


@dataclass(frozen=True, eq=False)
class Templates:
    """SIFT features of one object's rendered views.

    ``descriptors`` (N, 128) float32, ``model_points`` (N, 3) metres (model frame) and
    ``view`` (N,) int: the template each feature comes from.
    """

    descriptors: np.ndarray
    model_points: np.ndarray
    view: np.ndarray
    n_views: int


def sphere_directions(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors (a Fibonacci spiral)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5**0.5) * i
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _look_at(eye: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera (OpenCV axes) looking from ``eye`` at ``target``."""
    z = target - eye
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def mesh_colors(mesh) -> np.ndarray:
    """Per-vertex colours (V, 3) in [0, 1] of a trimesh (a UV texture is sampled at the
    vertices; a mesh without colour is mid grey)."""
    vis = getattr(mesh, "visual", None)
    try:
        if vis is not None and vis.kind == "texture":
            vis = vis.to_color()
        if vis is not None and vis.kind == "vertex":
            return np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3] / 255.0
        if vis is not None and vis.kind == "face":
            fc = np.asarray(vis.face_colors, dtype=np.float64)[:, :3] / 255.0
            out = np.zeros((len(mesh.vertices), 3))
            np.add.at(out, mesh.faces.ravel(), np.repeat(fc, 3, axis=0))
            cnt = np.bincount(mesh.faces.ravel(), minlength=len(mesh.vertices))
            return out / np.maximum(cnt, 1)[:, None]
    except Exception:  # trimesh's visuals raise many types on odd files
        pass
    return np.full((len(mesh.vertices), 3), 0.5)


def render_templates(mesh, n_views: int, size_px: int, sift) -> Templates:
    """Render ``n_views`` colour + depth views of ``mesh`` (metres) and keep their SIFT.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Model frame, metres, with vertex (or texture) colours.
    n_views : int
    size_px : int
        Template width and height; the object spans about 80 % of it.
    sift : cv2.SIFT

    Returns
    -------
    Templates
    """
    from u6d_bench.datasets.synth.render import Camera, render

    cv2 = _cv2()
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    N = np.asarray(mesh.vertex_normals, dtype=np.float64)
    C = mesh_colors(mesh)
    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    radius = float(np.linalg.norm(V - centre, axis=1).max())
    dist = 3.0 * radius
    f = 0.8 * (size_px / 2.0) * dist / radius
    K = np.array([[f, 0, (size_px - 1) / 2.0], [0, f, (size_px - 1) / 2.0], [0, 0, 1.0]])
    cam = Camera(K=K, width=size_px, height=size_px)
    rays = cam.pixel_rays()
    descs, pts, views = [], [], []
    for v, d in enumerate(sphere_directions(n_views)):
        R, t = _look_at(centre + dist * d, centre)
        r = render([(V @ R.T + t, F, N @ R.T)], cam, vertex_colors=[C])
        fg = r.label == 0
        if fg.sum() < 50:
            continue
        shade = 0.4 + 0.6 * np.abs(r.normal[..., 2:3])  # a head-light
        colour = (255.0 * r.color * shade).clip(0, 255).astype(np.uint8)
        # The scene's grey conversion, so that colours map to the same grey levels.
        gray = cv2.cvtColor(colour, cv2.COLOR_RGB2GRAY)
        kp, des = sift.detectAndCompute(gray, fg.astype(np.uint8) * 255)
        if des is None or not len(kp):
            continue
        uv = np.array([k.pt for k in kp])
        iu, iv = np.rint(uv).astype(int).T
        z = r.depth[iv, iu]
        ok = z > 0
        X_c = rays[iv[ok], iu[ok]] * z[ok, None]
        descs.append(des[ok])
        pts.append((X_c - t) @ R)  # camera -> model: R^T (x - t)
        views.append(np.full(int(ok.sum()), v))
    if not descs:
        raise U6DError("no SIFT features on any rendered view of the object",
                       hint="the mesh may be too small or untextured for sift-ransac.")
    return Templates(np.concatenate(descs).astype(np.float32), np.concatenate(pts),
                     np.concatenate(views), n_views)


def _mesh_of(obj: ObjectModel):
    """The object's mesh (metres); sift-ransac cannot work without one."""
    try:
        return obj.load_mesh()
    except U6DError as e:
        raise U6DError(f"sift-ransac renders templates from the mesh: {e.message}",
                       obj=obj.obj_id, hint=e.hint) from None


def match_mutual(desc_a: np.ndarray, desc_b: np.ndarray, ratio: float):
    """Matches a -> b that pass Lowe's ratio test and are mutual nearest neighbours.

    Returns
    -------
    ia, ib : (M,) int
    conf : (M,) float
        ``1 - d1 / d2`` of the a -> b match (higher = more distinctive).
    """
    from scipy.spatial import cKDTree

    if len(desc_a) < 1 or len(desc_b) < 2:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    d, j = cKDTree(desc_b).query(desc_a, k=2)
    keep = d[:, 0] < ratio * d[:, 1]
    back = cKDTree(desc_a).query(desc_b, k=1)[1]
    ia = np.flatnonzero(keep)
    ib = j[ia, 0]
    mutual = back[ib] == ia
    ia, ib = ia[mutual], ib[mutual]
    return ia, ib, 1.0 - d[ia, 0] / np.maximum(d[ia, 1], 1e-12)


class SiftRansac(Estimator):
    """SIFT matches to rendered templates + PROSAC on the lifted 3D-3D matches.

    Options: ``views`` rendered templates per object; ``template_px`` their size;
    ``sift_features`` keypoints kept in the scene; ``ratio`` Lowe's ratio; ``top_templates``
    views whose matches are pooled; ``min_matches``; ``ransac_threshold_m``;
    ``ransac_iterations``; ``inlier_threshold_m`` scoring; ``model_points``.
    """

    name: ClassVar[str] = "sift-ransac"
    extras: ClassVar[tuple[str, ...]] = ("baselines",)
    requires: ClassVar[tuple[str, ...]] = ("cv2",)
    defaults: ClassVar[dict[str, Any]] = {
        "views": 48,
        "template_px": 240,
        "sift_features": 6000,
        "ratio": 0.8,
        "top_templates": 3,
        "min_matches": 6,
        "ransac_threshold_m": 0.008,
        "ransac_iterations": 4000,
        "inlier_threshold_m": 0.01,
        "model_points": 2000,
    }

    def setup(self, objects: Mapping[int, ObjectModel]) -> None:
        cv2 = _cv2()
        o = self.options
        sift = cv2.SIFT_create()
        # templates first: they need the mesh and say so, where model_cloud would quietly
        # fall back to the evaluation points
        self.templates: dict[int, Templates] = {
            int(k): render_templates(_mesh_of(obj), o["views"], o["template_px"], sift)
            for k, obj in sorted(objects.items())
        }
        self.models = model_clouds(objects, o["model_points"], seed=self.seed)

    def _scene_features(self, rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray):
        cv2 = _cv2()
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        sift = cv2.SIFT_create(nfeatures=int(self.options["sift_features"]))
        valid = (depth_m > 0).astype(np.uint8) * 255
        kp, des = sift.detectAndCompute(gray, valid)
        if des is None or not len(kp):
            return np.zeros((0, 128), np.float32), np.zeros((0, 3))
        uv = np.array([k.pt for k in kp])
        iu = np.clip(np.rint(uv[:, 0]).astype(int), 0, depth_m.shape[1] - 1)
        iv = np.clip(np.rint(uv[:, 1]).astype(int), 0, depth_m.shape[0] - 1)
        z = depth_m[iv, iu].astype(np.float64)
        ok = np.isfinite(z) & (z > 0)
        u, v, z = iu[ok], iv[ok], z[ok]
        pts = np.column_stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
        return des[ok].astype(np.float32), pts

    def pose_from_matches(self, obj_id: int, s_des: np.ndarray, s_pts: np.ndarray, rng):
        """(R, t, inliers) of one object from scene features, or None."""
        o = self.options
        tpl = self.templates[obj_id]
        per_view = []
        for v in range(tpl.n_views):
            sel = np.flatnonzero(tpl.view == v)
            if len(sel) < 2:
                continue
            it, isc, conf = match_mutual(tpl.descriptors[sel], s_des, o["ratio"])
            if len(it):
                per_view.append((len(it), v, sel[it], isc, conf))
        per_view.sort(key=lambda e: (-e[0], e[1]))
        top = per_view[: int(o["top_templates"])]
        if not top or sum(e[0] for e in top) < o["min_matches"]:
            return None
        src = np.concatenate([tpl.model_points[e[2]] for e in top])
        dst = np.concatenate([s_pts[e[3]] for e in top])
        conf = np.concatenate([e[4] for e in top])
        res = prosac(src, dst, conf, o["ransac_threshold_m"],
                     max_iters=int(o["ransac_iterations"]), seed=rng)
        if not res.success or res.n_inliers < 3:
            return None
        R, t = kabsch(src[res.inliers], dst[res.inliers])
        return R, t, res.n_inliers

    def estimate(
        self,
        frame: Frame,
        rgb: np.ndarray | None,
        depth_m: np.ndarray,
        obj_ids: Sequence[int],
        masks: Mapping[int, np.ndarray] | None = None,
    ) -> list[Estimate]:
        if rgb is None:
            raise U6DError("sift-ransac needs the RGB image", path=frame.rgb_path,
                           hint="use a split with colour images, or a depth-only method.")
        rng = self.frame_rng(frame)
        K = np.asarray(frame.K, dtype=np.float64)
        s_des, s_pts = self._scene_features(rgb, depth_m, K)
        thr = self.options["inlier_threshold_m"]
        cands = []
        for oid in [int(i) for i in dict.fromkeys(obj_ids)]:
            if oid not in self.templates or len(s_des) < 2:
                continue
            found = self.pose_from_matches(oid, s_des, s_pts, rng)
            if found is None:
                continue
            R, t, n_in = found
            model = self.models[oid]
            # Depth agreement of the visible surface, discounted when few matches agree.
            score = visible_inlier_ratio(model, R[None], t[None], depth_m, K, thr)[0]
            score *= n_in / (n_in + 20.0)
            cands.append((float(score), oid, ("object", oid), R, t))
        return [
            Estimate(frame.scene_id, frame.im_id, o, float(s), R, t)
            for o, (s, R, t) in sorted(assign(cands).items())
        ]
