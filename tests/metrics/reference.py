"""Slow, obviously-correct references for the metric tests (loops, dense grids).

Nothing here is vectorised cleverly on purpose: each function follows its definition.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from u6d_bench.geometry.transforms import rotation_about_line


def transform(R, t, pts):
    return np.array([R @ x + t for x in pts])


def ref_add(R_e, t_e, R_g, t_g, pts):
    total = 0.0
    for x in pts:  # loop over points
        total += np.linalg.norm((R_e @ x + t_e) - (R_g @ x + t_g))
    return total / len(pts)


def ref_add_s(R_e, t_e, R_g, t_g, pts):
    est = transform(R_e, t_e, pts)
    total = 0.0
    for x in pts:  # each GT point to its nearest estimated point, brute force
        total += np.linalg.norm(est - (R_g @ x + t_g), axis=1).min()
    return total / len(pts)


def ref_sym(R_e, t_e, R_g, t_g, pts, Rs, ts, reduce=np.mean):
    best = math.inf
    est = transform(R_e, t_e, pts)
    for R_s, t_s in zip(Rs, ts):  # loop over the symmetry elements
        gt = transform(R_g @ R_s, R_g @ t_s + t_g, pts)
        best = min(best, float(reduce(np.linalg.norm(est - gt, axis=1))))
    return best


def ref_axis_min(R_e, t_e, R_g, t_g, pts, spec, reduce=np.mean, n_grid=720):
    """Dense angle grid per discrete element, then bounded refinement of the 4 best."""
    est = transform(R_e, t_e, pts)
    best = math.inf
    for R_k, t_k in zip(spec.R, spec.t):

        def f(theta, R_k=R_k, t_k=t_k):
            R_c, t_c = rotation_about_line(spec.axis, spec.axis_point, theta)
            R_s, t_s = R_c @ R_k, R_c @ t_k + t_c
            gt = pts @ (R_g @ R_s).T + (R_g @ t_s + t_g)
            return float(reduce(np.linalg.norm(est - gt, axis=1)))

        grid = np.linspace(0.0, 2 * np.pi, n_grid, endpoint=False)
        R_c, t_c = rotation_about_line(spec.axis, spec.axis_point, grid)
        R_sym = R_g @ R_c @ R_k  # (M, 3, 3): the GT turned by each grid angle
        t_sym = (R_g @ (R_c @ t_k + t_c)[..., None])[..., 0] + t_g
        gt = np.einsum("mij,nj->mni", R_sym, pts) + t_sym[:, None]
        vals = reduce(np.linalg.norm(est[None] - gt, axis=2), axis=1)
        step = grid[1]
        for j in np.argsort(vals)[:4]:
            r = minimize_scalar(
                f,
                bounds=(grid[j] - step, grid[j] + step),
                method="bounded",
                options={"xatol": 1e-12, "maxiter": 200},
            )
            best = min(best, float(r.fun), float(vals[j]))
    return best


def ref_re(R_e, R_g):
    """BOP's pose_error.re, transcribed."""
    error_cos = float(0.5 * (np.trace(R_e.dot(np.linalg.inv(R_g))) - 1.0))
    error_cos = min(1.0, max(-1.0, error_cos))
    return 180.0 * math.acos(error_cos) / np.pi


# ---------------------------------------------------------------- BOP transcription (mm)
def bop_rotation_matrix(angle, direction):
    """bop_toolkit_lib.transform.rotation_matrix (rotation part)."""
    sina, cosa = math.sin(angle), math.cos(angle)
    direction = np.asarray(direction[:3], dtype=np.float64)
    direction = direction / np.linalg.norm(direction)
    R = np.diag([cosa, cosa, cosa])
    R += np.outer(direction, direction) * (1.0 - cosa)
    direction = direction * sina
    R += np.array(
        [
            [0.0, -direction[2], direction[1]],
            [direction[2], 0.0, -direction[0]],
            [-direction[1], direction[0], 0.0],
        ]
    )
    return R


def bop_get_symmetry_transformations(model_info, max_sym_disc_step):
    """bop_toolkit_lib.misc.get_symmetry_transformations, transcribed."""
    trans_disc = [{"R": np.eye(3), "t": np.array([[0, 0, 0]]).T}]
    for sym in model_info.get("symmetries_discrete", []):
        sym_4x4 = np.reshape(sym, (4, 4))
        trans_disc.append({"R": sym_4x4[:3, :3], "t": sym_4x4[:3, 3].reshape((3, 1))})
    trans_cont = []
    for sym in model_info.get("symmetries_continuous", []):
        axis = np.array(sym["axis"])
        offset = np.array(sym["offset"]).reshape((3, 1))
        discrete_steps_count = int(np.ceil(np.pi / max_sym_disc_step))
        discrete_step = 2.0 * np.pi / discrete_steps_count
        for i in range(0, discrete_steps_count):  # toolkit cea62d6: the identity included
            R = bop_rotation_matrix(i * discrete_step, axis)
            t = -R.dot(offset) + offset
            trans_cont.append({"R": R, "t": t})
    trans = []
    for tran_disc in trans_disc:
        if len(trans_cont):
            for tran_cont in trans_cont:
                R = tran_cont["R"].dot(tran_disc["R"])
                t = tran_cont["R"].dot(tran_disc["t"]) + tran_cont["t"]
                trans.append({"R": R, "t": t})
        else:
            trans.append(tran_disc)
    return trans


def bop_transform_pts_Rt(pts, R, t):
    pts_t = R.dot(pts.T) + t.reshape((3, 1))
    return pts_t.T


def bop_project_pts(pts, K, R, t):
    P = K.dot(np.hstack((R, t.reshape((3, 1)))))
    pts_h = np.hstack((pts, np.ones((pts.shape[0], 1))))
    pts_im = P.dot(pts_h.T)
    pts_im /= pts_im[2, :]
    return pts_im[:2, :].T


def bop_mssd(R_est, t_est, R_gt, t_gt, pts, syms):
    """bop_toolkit_lib.pose_error.mssd, transcribed."""
    pts_est = bop_transform_pts_Rt(pts, R_est, t_est)
    es = []
    for sym in syms:
        R_gt_sym = R_gt.dot(sym["R"])
        t_gt_sym = R_gt.dot(sym["t"]) + t_gt.reshape((3, 1))
        pts_gt_sym = bop_transform_pts_Rt(pts, R_gt_sym, t_gt_sym)
        es.append(np.linalg.norm(pts_est - pts_gt_sym, axis=1).max())
    return min(es)


def bop_mspd(R_est, t_est, R_gt, t_gt, K, pts, syms):
    """bop_toolkit_lib.pose_error.mspd, transcribed."""
    proj_est = bop_project_pts(pts, K, R_est, t_est)
    es = []
    for sym in syms:
        R_gt_sym = R_gt.dot(sym["R"])
        t_gt_sym = R_gt.dot(sym["t"]) + t_gt.reshape((3, 1))
        proj_gt_sym = bop_project_pts(pts, K, R_gt_sym, t_gt_sym)
        es.append(np.linalg.norm(proj_est - proj_gt_sym, axis=1).max())
    return min(es)
