"""Colour images: Lambertian objects of uniform albedo on a textured table."""

from __future__ import annotations

import numpy as np

#: Light that reaches surfaces facing away from the lamp (fraction of albedo).
AMBIENT = 0.35
BACKGROUND = np.array([40.0, 42.0, 46.0])


def _table_factor(xy: np.ndarray) -> np.ndarray:
    """Brightness factor (P,) of the wood grain at world xy (P, 2), metres."""
    x, y = xy[:, 0], xy[:, 1]
    grain = np.sin(2 * np.pi * (y + 0.01 * np.sin(2 * np.pi * x / 0.23)) / 0.011)
    rings = np.sin(2 * np.pi * (x / 0.31 + y / 0.17))
    return 1.0 + 0.07 * grain + 0.05 * rings


def shade(
    label: np.ndarray,
    normal: np.ndarray,
    albedos: np.ndarray,
    table_xy: np.ndarray | None,
    table_base: np.ndarray,
    light_c: np.ndarray,
    object_albedo: np.ndarray | None = None,
) -> np.ndarray:
    """Shade a rendering.

    Parameters
    ----------
    label : (H, W) int
        Mesh index, ``len(albedos)`` for the table, -1 for nothing.
    normal : (H, W, 3) float
        Unit normals in the camera frame.
    albedos : (M, 3) float in [0, 1]
    table_xy : (P, 2) float or None
        World xy (metres) of the table pixels, ``label == M``, in row-major order.
    table_base : (3,) float
    light_c : (3,) float
        Unit direction towards the light, camera frame.
    object_albedo : (H, W, 3) float, optional
        Per-pixel albedo of the object pixels (textured objects), replacing ``albedos``
        there.

    Returns
    -------
    (H, W, 3) float in [0, 255]
    """
    M = len(albedos)
    # One gather from a colour table: objects, the table's base colour, the background.
    lut = np.vstack([albedos, table_base[None, :], BACKGROUND[None, :] / 255.0]).astype(np.float32)
    idx = np.where(label < 0, M + 1, label)
    lam = np.clip(normal @ np.asarray(light_c, dtype=np.float32), 0.0, 1.0)
    light = AMBIENT + (1.0 - AMBIENT) * lam
    light[label < 0] = 1.0  # the background is not lit
    tab = label == M
    if table_xy is not None and tab.any():
        light[tab] *= _table_factor(np.asarray(table_xy))
    colour = lut[idx]
    if object_albedo is not None:
        obj = (label >= 0) & (label < M)
        colour[obj] = object_albedo[obj]
    return 255.0 * colour * light[..., None]
