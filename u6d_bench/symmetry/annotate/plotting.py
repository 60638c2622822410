"""A picture of the mesh with its symmetry axes drawn and labelled (matplotlib)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.symmetry.annotate.annotator import Annotation
from u6d_bench.symmetry.spec import SymmetryCase

_COLOURS = {2: "tab:blue", 3: "tab:green", 4: "tab:orange", 5: "tab:purple", 6: "tab:red"}


def plot_axes(annotation: Annotation, points_m: np.ndarray, path, *, title: str | None = None):
    """Save a 3-D scatter of ``points_m`` (mm on the axes) with the symmetry axes.

    Parameters
    ----------
    annotation : Annotation
    points_m : (N, 3) float
        Surface samples in metres (a few thousand are plenty).
    path : str or Path
        PNG (or any format matplotlib writes).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = annotation.spec
    P = np.asarray(points_m) * 1000.0
    centre = P.mean(axis=0)
    half = 0.6 * annotation.diameter_m * 1000.0
    fig = plt.figure(figsize=(6.4, 6.4))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*P[:: max(1, len(P) // 4000)].T, s=1, c="0.6", alpha=0.35, depthshade=False)
    shown = annotation.appearance or annotation.geometric
    for a in shown.axes:
        d = np.asarray(a.direction)
        p0 = np.asarray(a.point) * 1000.0
        p0 = p0 + d * ((centre - p0) @ d)
        seg = np.stack([p0 - half * d, p0 + half * d])
        if a.order == math.inf:
            colour, label = "black", "C-inf"
        elif a.kind == "flip":
            colour, label = "tab:blue", "flip"
        else:
            colour, label = _COLOURS.get(int(a.order), "tab:brown"), f"C{int(a.order)}"
        ax.plot(*seg.T, color=colour, lw=2)
        ax.text(*(seg[1] * 1.0), label, color=colour, fontsize=9)
    if c.case == SymmetryCase.SPHERE:
        assert c.sphere_center is not None  # what makes it case 4
        c_mm = c.sphere_center * 1000.0
        ax.scatter(*c_mm, color="red", s=40)
        ax.text(*c_mm, "SO(3) centre", color="red")
    for setter, k in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
        setter(centre[k] - half, centre[k] + half)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    name = annotation.path.name if annotation.path else "mesh"
    geo = annotation.geometric.spec.group_name
    app = "" if annotation.appearance is None else f", appearance {shown.spec.group_name}"
    ax.set_title(title or f"{name}: geometry {geo}{app}")
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
    except (OSError, ValueError) as e:
        raise U6DError(f"cannot write plot: {e}", path=path) from None
    finally:
        plt.close(fig)
