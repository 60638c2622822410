"""Surface colour of a trimesh mesh: vertex colours, face colours or a texture image.

Returns a function ``(face_idx, barycentric) -> RGB in [0, 1]`` for the sampler, or None
where the mesh carries no usable colour (a texture without its image, a constant colour).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: A colour channel varying by less than this (in [0, 1]) over the mesh is "no colour".
CONSTANT_STD = 0.01


#: ``fn(face_idx (n,), bary (n, 3)) -> (n, 3)`` RGB in [0, 1].
ColourFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def colour_source(mesh) -> tuple[ColourFn | None, str]:
    """Find the mesh's colour.

    Parameters
    ----------
    mesh : trimesh.Trimesh

    Returns
    -------
    fn : callable or None
        ``fn(face_idx (n,), bary (n, 3)) -> (n, 3)`` RGB in [0, 1].
    description : str
        Which source was used, or why none was (for the summary).
    """
    visual = getattr(mesh, "visual", None)
    if visual is None:
        return None, "no colour"
    kind = getattr(visual, "kind", None)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if kind == "vertex":
        vc = np.asarray(visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
        if vc.std(axis=0).max() < CONSTANT_STD:
            return None, "vertex colours are constant"

        def from_vertices(idx, bary):
            return np.einsum("nk,nkc->nc", bary, vc[faces[idx]])

        return from_vertices, "vertex colours"
    if kind == "face":
        fc = np.asarray(visual.face_colors, dtype=np.float64)[:, :3] / 255.0
        if fc.std(axis=0).max() < CONSTANT_STD:
            return None, "face colours are constant"
        return (lambda idx, bary: fc[idx]), "face colours"
    if kind == "texture":
        uv = getattr(visual, "uv", None)
        material = getattr(visual, "material", None)
        image = getattr(material, "image", None)
        if image is None:
            image = getattr(material, "baseColorTexture", None)
        if uv is None or image is None:
            return None, "texture coordinates but no texture image"
        img = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
        if img.reshape(-1, 3).std(axis=0).max() < CONSTANT_STD:
            return None, "texture image is constant"
        uv = np.asarray(uv, dtype=np.float64)
        h, w = img.shape[:2]

        def from_texture(idx, bary):
            st = np.einsum("nk,nkc->nc", bary, uv[faces[idx]])
            st = st - np.floor(st)  # wrap repeated textures
            col = np.clip((st[:, 0] * (w - 1)).round().astype(int), 0, w - 1)
            row = np.clip(((1.0 - st[:, 1]) * (h - 1)).round().astype(int), 0, h - 1)
            return img[row, col]

        return from_texture, "texture image"
    return None, "no colour"
