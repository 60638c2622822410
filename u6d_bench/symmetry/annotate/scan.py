"""Scanned mesh or CAD model? The annotator's automatic tolerance (``--tol-rel auto``).

A scan's surface is noisy: its symmetries hold only to a few percent of the diameter
(the YCB-V cans are out of round by ~2 %, the boxes bulge), so the CAD tolerance of 1 %
calls them C1; the reviewed specs of ``symmetry_specs/`` use 2.5 % (YCB-V) to 4 % (LM-O)
for that reason (docs/symmetry.md). A CAD model's flat parts are exactly flat: many
adjacent faces are coplanar to rounding, where a scan (noise on every vertex) has almost
none. So: a mesh with at least :data:`MIN_SCAN_VERTICES` vertices of which fewer than
:data:`MAX_SCAN_COPLANAR` of the adjacent face pairs are coplanar is taken as a scan.

Measured (face pairs within 0.06 degrees of coplanar): the 21 YCB-V meshes 0.3-3.1 %
(8,000 vertices each), the LM-O models decimated in tests/data 0.6-1.5 %; trimesh boxes,
cylinders, prisms, a box-handled mug 33-98 %; a tetrahedron or an icosphere 0 % but with
a few hundred vertices at most.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The tolerances chosen by ``auto`` (fractions of the diameter).
CAD_TOL_REL = 0.01
SCAN_TOL_REL = 0.025
#: A scan has at least this many (merged) vertices ...
MIN_SCAN_VERTICES = 1000
#: ... and fewer than this share of its adjacent face pairs coplanar.
MAX_SCAN_COPLANAR = 0.05
#: Adjacent faces within this angle (radians, ~0.06 degrees) count as coplanar.
COPLANAR_RAD = 1e-3


@dataclass(frozen=True)
class MeshKind:
    """What :func:`mesh_kind` found.

    Attributes
    ----------
    scan : bool
    vertices : int
        Vertices after merging duplicates (texture seams split them in OBJ files).
    coplanar : float
        Share of adjacent face pairs that are coplanar (within ``COPLANAR_RAD``).
    """

    scan: bool
    vertices: int
    coplanar: float


def mesh_kind(vertices: np.ndarray, faces: np.ndarray) -> MeshKind:
    """Whether a mesh looks scanned (noisy, dense) or modelled (exactly flat parts).

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    MeshKind

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box((0.1, 0.2, 0.3))
    >>> v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.01)
    >>> k = mesh_kind(v, f)
    >>> k.scan, k.coplanar > 0.9
    (False, True)
    >>> noisy = v + np.random.default_rng(0).normal(0, 1e-4, v.shape)  # 0.1 mm of noise
    >>> mesh_kind(noisy, f).scan
    True
    """
    import trimesh

    m = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64),
                        process=True, validate=False)
    n_v = len(np.unique(m.faces))  # referenced vertices, merged
    angles = m.face_adjacency_angles
    coplanar = float(np.mean(angles < COPLANAR_RAD)) if len(angles) else 1.0
    return MeshKind(scan=bool(n_v >= MIN_SCAN_VERTICES and coplanar < MAX_SCAN_COPLANAR),
                    vertices=n_v, coplanar=coplanar)


def auto_tolerance(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, str]:
    """The tolerance ``--tol-rel auto`` uses, and why (for the summary and provenance).

    Returns
    -------
    tol_rel : float
        :data:`SCAN_TOL_REL` for a scan, else :data:`CAD_TOL_REL`.
    note : str
        The evidence, e.g. ``auto, the mesh looks scanned (8,177 vertices, 0.8% of
        adjacent face pairs coplanar); ... so 2.5% ...``.
    """
    k = mesh_kind(vertices, faces)
    evidence = (f"{k.vertices:,} vertices, {100 * k.coplanar:.1f}% of adjacent face pairs "
                "coplanar")
    if k.scan:
        return SCAN_TOL_REL, (
            f"auto, the mesh looks scanned ({evidence}); a scan's symmetries hold only to a "
            f"few % of its diameter, so {100 * SCAN_TOL_REL:g}% (--tol-rel 0.01 for the CAD "
            "1%)")
    why = ("its flat parts are exactly flat" if k.coplanar >= MAX_SCAN_COPLANAR
           else f"fewer than {MIN_SCAN_VERTICES:,} vertices")
    return CAD_TOL_REL, (f"auto, the mesh looks modelled, not scanned ({evidence}: {why}), "
                         f"so {100 * CAD_TOL_REL:g}%")
