"""The result does not depend on where the mesh sits: a law over random rigid motions."""

import numpy as np
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapes import SHAPES

from u6d_bench.geometry.transforms import random_rotations
from u6d_bench.symmetry.annotate import Options, annotate_mesh

OPTS = Options(tol_rel=0.01, n_reference=12_000, n_probes=1_000)  # the CAD tolerance
BASE = {name: SHAPES[name][0]() for name in ("box321", "hex_prism", "cone", "mug_mid")}
_ref: dict = {}


def _moved(mesh, R, t):
    return trimesh.Trimesh(mesh.vertices @ R.T + t, mesh.faces, process=False)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(sorted(BASE)),
    seed=st.integers(0, 2**31 - 1),
    scale_t=st.floats(0.0, 2.0),
)
def test_invariant_under_rigid_motion(name, seed, scale_t):
    if name not in _ref:
        _ref[name] = annotate_mesh(BASE[name], OPTS).spec
    ref = _ref[name]
    rng = np.random.default_rng(seed)
    R = random_rotations(1, rng)[0]
    t = rng.normal(size=3) * scale_t
    spec = annotate_mesh(_moved(BASE[name], R, t), OPTS).spec
    assert spec.group_name == ref.group_name
    assert len(spec.R) == len(ref.R)
    # Same symmetry set, expressed in the moved frame: M S M^-1.
    if spec.case == 3:
        assert abs(spec.axis @ (R @ ref.axis)) > np.cos(np.radians(1.0))
        d = (R @ ref.axis_point + t) - spec.axis_point
        assert np.linalg.norm(d - spec.axis * (d @ spec.axis)) < 1e-3
    else:
        Rm = np.einsum("ij,kjl,ml->kim", R, ref.R, R)
        rel = np.einsum("aji,bjk->abik", Rm, spec.R)
        ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1)))
        assert (ang.min(axis=1) < 1.5).all()
