"""MSSD and MSPD in the BOP toolkit's own order of operations, one pair at a time.

The slow exact path of :mod:`u6d_bench.metrics.bop_errors`. Floating-point results depend
on the order of the operations: the toolkit (commit cea62d6) computes
``(R_e x + t_e) - (R_g S x + (R_g t_S + t_g))`` per vertex with numpy's ``dot`` on
``(3, 1)`` translations, and samples each continuous symmetry with
``transform.rotation_matrix``. Written again from those functions' definitions
(``pose_error.mssd`` / ``mspd``, ``misc.transform_pts_Rt`` / ``project_pts`` /
``get_symmetry_transformations``, ``transform.rotation_matrix`` / ``unit_vector``), with
the same array shapes, so that the same numpy calls reach the same BLAS routines and an
error that meets a threshold is decided as the toolkit decides it. (A "GT shifted by
exactly 12 mm" estimate gives 12.000000000000007 mm in that order, and 11.999999999999998
in the algebraically equal ``(R_e - R_g S) x + c``.)

The fast kernels compute the same quantities in another order; the evaluator recomputes
here every pair whose fast value lies within :func:`band` of a threshold or of another
candidate's error (``tests/conformance/test_threshold_ties.py`` checks this module's values
bit for bit against the toolkit's functions run by the toolkit's interpreter).
"""

from __future__ import annotations

import math

import numpy as np

#: Relative width of the band around a threshold inside which a fast value is recomputed
#: here. The fast kernels differ from this order by a few ulps of the coordinates'
#: magnitude (~1e-16 relative); 1e-9 leaves six orders of magnitude of margin.
BAND_REL = 1e-9


def band(scale: np.ndarray | float) -> np.ndarray:
    """Half-width of the recompute band for values of magnitude ``scale`` (same units)."""
    return BAND_REL * (1.0 + np.abs(np.asarray(scale, np.float64)))


def _unit_vector(data) -> np.ndarray:
    data = np.array(data, dtype=np.float64, copy=True)
    data /= math.sqrt(np.dot(data, data))
    return data


def rotation_matrix(angle: float, direction) -> np.ndarray:
    """``transform.rotation_matrix(angle, direction)[:3, :3]``, same operations."""
    sina = math.sin(angle)
    cosa = math.cos(angle)
    direction = _unit_vector(np.asarray(direction)[:3])
    R = np.diag([cosa, cosa, cosa])
    R += np.outer(direction, direction) * (1.0 - cosa)
    direction *= sina
    R += np.array([[0.0, -direction[2], direction[1]],
                   [direction[2], 0.0, -direction[0]],
                   [-direction[1], direction[0], 0.0]])
    M = np.identity(4)
    M[:3, :3] = R
    return M[:3, :3]


def symmetry_transformations(model_info: dict, max_sym_disc_step: float) -> list[dict]:
    """``misc.get_symmetry_transformations``: a list of ``{"R": (3, 3), "t": (3, 1)}``."""
    trans_disc = [{"R": np.eye(3), "t": np.array([[0, 0, 0]]).T}]
    for sym in model_info.get("symmetries_discrete") or []:
        sym_4x4 = np.reshape(sym, (4, 4))
        trans_disc.append({"R": sym_4x4[:3, :3], "t": sym_4x4[:3, 3].reshape((3, 1))})
    trans_cont = []
    for sym in model_info.get("symmetries_continuous") or []:
        axis = np.array(sym["axis"])
        offset = np.array(sym["offset"]).reshape((3, 1))
        steps = int(np.ceil(np.pi / max_sym_disc_step))
        step = 2.0 * np.pi / steps
        for i in range(steps):
            R = rotation_matrix(i * step, axis)
            trans_cont.append({"R": R, "t": -R.dot(offset) + offset})
    if not trans_cont:
        return trans_disc
    return [{"R": c["R"].dot(d["R"]), "t": c["R"].dot(d["t"]) + c["t"]}
            for d in trans_disc for c in trans_cont]


def _transform(pts, R, t):
    return (R.dot(pts.T) + t.reshape((3, 1))).T


def _project(pts, K, R, t):
    P = K.dot(np.hstack((R, t)))
    pts_h = np.hstack((pts, np.ones((pts.shape[0], 1))))
    pts_im = P.dot(pts_h.T)
    pts_im /= pts_im[2, :]
    return pts_im[:2, :].T


def mssd_one(R_e, t_e, R_g, t_g, pts, syms) -> float:
    """``pose_error.mssd`` of one pair (t as given: reshaped to (3, 1) as the toolkit's)."""
    t_e, t_g = np.reshape(t_e, (3, 1)), np.reshape(t_g, (3, 1))
    pts_est = _transform(pts, R_e, t_e)
    es = []
    for sym in syms:
        pts_gt_sym = _transform(pts, R_g.dot(sym["R"]), R_g.dot(sym["t"]) + t_g)
        es.append(np.linalg.norm(pts_est - pts_gt_sym, axis=1).max())
    return float(min(es))


def mspd_one(R_e, t_e, R_g, t_g, K, pts, syms) -> float:
    """``pose_error.mspd`` of one pair."""
    t_e, t_g = np.reshape(t_e, (3, 1)), np.reshape(t_g, (3, 1))
    proj_est = _project(pts, K, R_e, t_e)
    es = []
    for sym in syms:
        proj_gt_sym = _project(pts, K, R_g.dot(sym["R"]), R_g.dot(sym["t"]) + t_g)
        es.append(np.linalg.norm(proj_est - proj_gt_sym, axis=1).max())
    return float(min(es))


def center_distance(t_e, t_g) -> float:
    """``np.linalg.norm(t_e - t_g)`` on (3, 1) vectors: eval_calc_errors.py's shortcut test."""
    return float(np.linalg.norm(np.reshape(t_e, (3, 1)) - np.reshape(t_g, (3, 1))))
