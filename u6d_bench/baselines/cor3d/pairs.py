"""Training targets of 3DCor: scene segmentation labels and (object, scene) voxel pairs.

A pair (object point m, scene point s) is *positive* when s lies within ``pos_m`` (1 cm)
of the ground-truth pose applied to some symmetry-equivalent copy of m, i.e.
``min_S ||P_g(S m) - s|| < pos_m``, and *negative* when every copy is farther than
``neg_m`` (10 cm). For a symmetric object a scene point thus matches the whole orbit of its
model point, and the network is never told that two indistinguishable points differ.
Everything is computed in the model frame (scene points mapped by ``P_g^-1``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from u6d_bench.geometry.transforms import random_rotations
from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

#: Samples per continuous axis for the orbit of a point (10 degrees: 9 mm at 5 cm radius).
CONTINUOUS_STEPS = 36
#: Rotations standing in for SO(3) about a sphere's centre.
SPHERE_SAMPLES = 128


def symmetry_elements(spec: SymmetrySpec, continuous_steps: int = CONTINUOUS_STEPS):
    """A finite set of the object's symmetries (model frame): (R (K,3,3), t (K,3)) metres.

    Identity first. A continuous axis is sampled every 360/``continuous_steps`` degrees;
    a sphere by random rotations about its centre (fixed seed).
    """
    if spec.case == SymmetryCase.SPHERE:
        R = np.concatenate([np.eye(3)[None], random_rotations(SPHERE_SAMPLES - 1, 0)])
        c = np.asarray(spec.sphere_center, dtype=np.float64)
        return R, c - R @ c
    return spec.elements(continuous_steps=continuous_steps)


def to_model_frame(points_cam: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Camera-frame points mapped into the model frame of pose (R, t): ``R^T (x - t)``."""
    return (np.asarray(points_cam, dtype=np.float64) - t) @ R


def object_labels(scene_model: np.ndarray, obj_xyz: np.ndarray, tol_m: float) -> np.ndarray:
    """Scene points (already in the model frame) within ``tol_m`` of the object's surface."""
    if len(scene_model) == 0:
        return np.zeros(0, dtype=bool)
    d, _ = cKDTree(obj_xyz).query(scene_model, distance_upper_bound=tol_m)
    return np.isfinite(d)


def sample_pairs(
    obj_xyz: np.ndarray,
    scene_model: np.ndarray,
    seg: np.ndarray,
    elements: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
    *,
    k1: int = 100,
    k2: int = 600,
    pos_m: float = 0.01,
    neg_m: float = 0.10,
    tree: cKDTree | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positive and negative (object voxel, scene voxel) pairs of one training sample.

    Parameters
    ----------
    obj_xyz : (No, 3) float
        Object voxels, model frame, metres.
    scene_model : (Ns, 3) float
        Scene voxels mapped into the model frame by the GT pose, metres.
    seg : (Ns,) bool
        Scene voxels on the object (positives are drawn among them).
    elements : (R (K,3,3), t (K,3))
        Symmetries of the object, model frame (:func:`symmetry_elements`).
    rng : Generator
    k1, k2 : int
        Positives and negatives wanted (the paper: 100 and 600). Fewer positives are
        repeated to k1; none when the object is not visible.
    pos_m, neg_m : float
        Positive / negative distance thresholds, metres.

    Returns
    -------
    obj_idx (P,), scene_idx (P,) int64 and label (P,) float32 (1 positive, 0 negative).
    """
    Rs, ts = elements
    tree = tree or cKDTree(obj_xyz)
    no, ns = len(obj_xyz), len(scene_model)
    oi, si, lab = [], [], []

    on = np.nonzero(seg)[0]
    if len(on) and k1 > 0:
        cand = rng.choice(on, size=min(len(on), 4 * k1), replace=False)
        # every symmetric copy of each scene point: S_k^-1 x = R_k^T (x - t_k)
        q = np.einsum("kji,kpj->kpi", Rs, scene_model[cand][None] - ts[:, None])
        d, idx = tree.query(q.reshape(-1, 3), distance_upper_bound=pos_m)
        d = d.reshape(len(Rs), len(cand))
        idx = idx.reshape(len(Rs), len(cand))
        valid = np.isfinite(d)
        keep = valid.any(axis=0)
        if keep.any():
            # a random valid copy per point: random keys, invalid ones pushed to the end
            score = np.where(valid, rng.random(valid.shape), 2.0)
            k = np.argmin(score, axis=0)
            pos_s = cand[keep]
            pos_o = idx[k, np.arange(len(cand))][keep]
            take = rng.choice(len(pos_s), size=k1, replace=len(pos_s) < k1)
            oi.append(pos_o[take])
            si.append(pos_s[take])
            lab.append(np.ones(k1, np.float32))

    if ns and no and k2 > 0:
        m = 4 * k2
        s_any = rng.integers(0, ns, m // 2)
        s_on = rng.choice(on, m - m // 2) if len(on) else rng.integers(0, ns, m - m // 2)
        s = np.concatenate([s_any, s_on])
        o = rng.integers(0, no, m)
        copies = np.einsum("kij,pj->kpi", Rs, obj_xyz[o]) + ts[:, None]  # (K, P, 3)
        dmin = np.linalg.norm(copies - scene_model[s][None], axis=-1).min(axis=0)
        far = np.nonzero(dmin > neg_m)[0]
        far = far[rng.permutation(len(far))][:k2]
        oi.append(o[far])
        si.append(s[far])
        lab.append(np.zeros(len(far), np.float32))

    if not oi:
        e = np.zeros(0, np.int64)
        return e, e, np.zeros(0, np.float32)
    return (
        np.concatenate(oi).astype(np.int64),
        np.concatenate(si).astype(np.int64),
        np.concatenate(lab),
    )
