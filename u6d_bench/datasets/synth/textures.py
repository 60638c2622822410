"""Procedural surface textures, invariant under each object's symmetry group.

Real YCB and GraspNet objects carry prints, labels and stripes that 2D feature matchers
rely on; the uniformly coloured objects of the first presets gave them nothing. A
texture here is a solid texture: an albedo as a function of the model-frame point, so
that the same object looks the same in every scene and in the models' vertex colours.

Each texture is evaluated at a *canonical representative* of the point's orbit under
the object's symmetry group, so the appearance has exactly the symmetries the spec
declares (the evaluation's symmetry group stays the visual one):

- finite group: of the images ``S_k p`` the one furthest along a fixed generic
  direction (the set ``{S_k p}`` is the same for every point of the orbit);
- continuous axis: the point's height along the axis and its distance from it, laid on
  one fixed half-plane, then the discrete flips as for a finite group;
- sphere: no point is special, so the colour is uniform.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

KINDS = ("uniform", "stripes", "checker", "noise", "label")
#: A fixed generic direction that picks the canonical image of a point.
_W = np.array([0.5773, 0.6312, 0.5182]) / np.linalg.norm([0.5773, 0.6312, 0.5182])


@dataclass(frozen=True, eq=False)
class Texture:
    """A solid texture.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    base, accent : (3,) float
        Albedos in [0, 1].
    scale_m : float
        Stripe period, checker cell or noise cell, metres.
    direction : (3,) float
        Unit direction of stripes and label bands (model frame).
    """

    kind: str
    base: np.ndarray
    accent: np.ndarray
    scale_m: float
    direction: np.ndarray


def texture_for(obj_id: int, color: np.ndarray, spec: SymmetrySpec) -> Texture:
    """The fixed texture of a synthetic object (a fifth of them stay uniform).

    Stripes and label bands of an object with a continuous axis run around that axis,
    which keeps them invariant; other objects get a random direction.
    """
    rng = np.random.default_rng([17, int(obj_id)])
    kind = "uniform" if spec.case == SymmetryCase.SPHERE else KINDS[int(obj_id) % len(KINDS)]
    base = np.asarray(color, dtype=np.float64)
    # A contrasting accent: the complementary colour, darkened or lightened.
    accent = np.clip(1.0 - base, 0.0, 1.0) * rng.uniform(0.55, 0.9)
    if spec.axis is not None:
        direction = np.asarray(spec.axis, dtype=np.float64)
    else:
        d = rng.normal(size=3)
        direction = d / np.linalg.norm(d)
    return Texture(kind, base, accent, float(rng.uniform(0.012, 0.025)), direction)


def canonical_points(spec: SymmetrySpec, p: np.ndarray) -> np.ndarray:
    """A representative (P, 3) of each point's orbit under the symmetry group.

    Parameters
    ----------
    spec : SymmetrySpec
    p : (P, 3) float
        Model-frame points, metres.

    Returns
    -------
    (P, 3) float
        Equal for any two points that a symmetry maps onto each other.
    """
    p = np.asarray(p, dtype=np.float64)
    if spec.case == SymmetryCase.SPHERE:
        return np.zeros_like(p)
    if spec.axis is None:
        return _finite_canonical(spec.R, spec.t, p)
    q = _cylinder_canonical(spec, p)
    if len(spec.R) == 1:
        return q
    imgs = np.einsum("kij,pj->kpi", spec.R, q) + spec.t[:, None, :]
    imgs = np.stack([_cylinder_canonical(spec, im) for im in imgs])
    return _pick(imgs)


def _finite_canonical(R: np.ndarray, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    if len(R) == 1:
        return p
    return _pick(np.einsum("kij,pj->kpi", R, p) + t[:, None, :])


def _pick(imgs: np.ndarray) -> np.ndarray:
    """Of (K, P, 3) candidate images per point, the one furthest along ``_W``."""
    k = np.argmax(imgs @ _W, axis=0)
    return imgs[k, np.arange(imgs.shape[1])]


def _cylinder_canonical(spec: SymmetrySpec, p: np.ndarray) -> np.ndarray:
    a = np.asarray(spec.axis, dtype=np.float64)
    c = np.asarray(spec.axis_point, dtype=np.float64)
    d = p - c
    h = d @ a
    rho = np.linalg.norm(d - h[:, None] * a, axis=1)
    e = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e /= np.linalg.norm(e)
    return c + h[:, None] * a + rho[:, None] * e


def _hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer lattice point."""
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663)
    h ^= iz.astype(np.int64) * 83492791 + seed * 2654435761
    h = (h ^ (h >> 13)) * 1274126177
    h ^= h >> 16
    return (h & 0xFFFFFF).astype(np.float64) / float(1 << 24)


def _value_noise(q: np.ndarray, cell: float, seed: int) -> np.ndarray:
    """Trilinear value noise in [0, 1) at points (P, 3) with cells of ``cell`` metres."""
    g = q / cell
    i = np.floor(g).astype(np.int64)
    f = g - i
    f = f * f * (3.0 - 2.0 * f)  # smoothstep: no creases at cell faces
    out = np.zeros(len(q))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = ((f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1])
                     * (f[:, 2] if dz else 1 - f[:, 2]))
                out += w * _hash01(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, seed)
    return out


def albedo_at(texture: Texture, spec: SymmetrySpec, p: np.ndarray, *, seed: int = 0
              ) -> np.ndarray:
    """Albedo (P, 3) in [0, 1] of the texture at model-frame points (P, 3), metres."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    base = np.broadcast_to(texture.base, (len(p), 3))
    if texture.kind == "uniform" or len(p) == 0:
        return np.array(base)
    q = canonical_points(spec, p)
    s = texture.scale_m
    if texture.kind == "stripes":
        x = np.sin(2.0 * np.pi * (q @ texture.direction) / s)
        mix = np.clip(0.5 + 2.0 * x, 0.0, 1.0)
    elif texture.kind == "checker":
        c = np.floor(q / s).astype(np.int64).sum(axis=1) & 1
        mix = c.astype(np.float64)
    elif texture.kind == "noise":
        n = (0.5 * _value_noise(q, s, seed) + 0.3 * _value_noise(q, s / 3.0, seed + 1)
             + 0.2 * _value_noise(q, s / 9.0, seed + 2))
        mix = np.clip((n - 0.4) * 4.0, 0.0, 1.0)
    elif texture.kind == "label":
        # A band around the object with dark "print" blocks inside it.
        # The band is centred on the model origin (the bounding-box centre).
        band = np.abs(q @ texture.direction) < 1.2 * s
        glyph = _hash01(*np.floor(q / (0.25 * s)).astype(np.int64).T, seed + 7) < 0.35
        out = np.array(base)
        out[band] = texture.accent
        out[band & glyph] *= 0.25
        return _wear(out, q, s, seed)
    else:  # pragma: no cover - kinds are fixed
        raise ValueError(texture.kind)
    out = base * (1.0 - mix[:, None]) + texture.accent * mix[:, None]
    return _wear(out, q, s, seed)


def _wear(albedo: np.ndarray, q: np.ndarray, s: float, seed: int) -> np.ndarray:
    """Low-frequency brightness variation (fading, dirt) and sparse small prints (text,
    logos), so that a repeating pattern still has distinctive, corner-rich patches, as
    real packaging does."""
    w = _value_noise(q, 2.5 * s, seed + 11)
    out = albedo * (0.65 + 0.7 * w)[:, None]
    cell = np.floor(q / (0.3 * s)).astype(np.int64).T
    ink = _hash01(*cell, seed + 23)
    out[ink < 0.08] *= 0.15  # dark print
    out[ink > 0.95] = 0.5 + 0.5 * out[ink > 0.95]  # light print
    return np.clip(out, 0.0, 1.0)
