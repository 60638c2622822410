"""SymmetrySpec: cases, group names, validation, elements, and the BOP discretisation."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from u6d_bench.errors import U6DError, U6DWarning
from u6d_bench.geometry.transforms import rotation_about_axis, rotation_angle, to_matrix
from u6d_bench.symmetry import SymmetrySpec

EGGBOX = [-0.999964, -0.00333777, -0.0077452, 0.232611, 0.00321462, -0.999869, 0.0158593,
          0.694388, -0.00779712, 0.0158338, 0.999844, -0.0792063, 0, 0, 0, 1]
GLUE = [-0.999633, 0.026679, 0.00479336, -0.262139, -0.0266744, -0.999644, 0.00100504,
        -0.197966, 0.00481847, 0.000876815, 0.999988, 0.0321652, 0, 0, 0, 1]


def rot(axis, deg):
    return to_matrix(rotation_about_axis(np.asarray(axis, float), np.radians(deg)), np.zeros(3))


@pytest.mark.parametrize(
    "gens, name, order",
    [
        ([], "C1", 1),
        ([rot([0, 0, 1], 180)], "C2", 2),
        ([rot([0, 0, 1], 72)], "C5", 5),
        ([rot([0, 0, 1], 180), rot([1, 0, 0], 180)], "D2", 4),
        ([rot([0, 0, 1], 90), rot([1, 0, 0], 180)], "D4", 8),
        ([rot([0, 0, 1], 60), rot([1, 0, 0], 180)], "D6", 12),
        ([rot([0, 0, 1], 90), rot([1, 0, 0], 90)], "O", 24),
        ([rot([1, 1, 1], 120), rot([0, 0, 1], 180)], "T", 12),
    ],
)
def test_finite_groups(gens, name, order):
    spec = SymmetrySpec.finite(gens, generators=True) if gens else SymmetrySpec.none()
    assert spec.group_name == name
    assert len(spec.R) == order
    assert spec.case == (1 if order == 1 else 2)
    np.testing.assert_allclose(spec.R[0], np.eye(3))


def test_icosahedral_group():
    phi = (1 + 5**0.5) / 2
    spec = SymmetrySpec.finite([rot([0, 1, phi], 72), rot([0, 0, 1], 180)], generators=True)
    assert spec.group_name == "I" and len(spec.R) == 60


def test_case_is_derived_from_content():
    assert SymmetrySpec.none().case == 1
    assert SymmetrySpec.continuous([0, 0, 2]).case == 3
    assert SymmetrySpec.continuous([0, 0, 1]).group_name == "C-inf"
    d = SymmetrySpec.continuous([0, 0, 1], discrete=[rot([1, 0, 0], 180)])
    assert d.group_name == "D-inf" and d.has_flip
    assert SymmetrySpec.sphere([0, 0, 0.1]).case == 4


def test_incomplete_group_is_completed_with_warning_naming_elements():
    with pytest.warns(U6DWarning, match="added 1 element"):
        spec = SymmetrySpec.finite([rot([0, 0, 1], 90), rot([0, 0, 1], 180)], obj=7)
    assert len(spec.R) == 4
    with pytest.raises(U6DError, match="not closed"):
        SymmetrySpec.finite([rot([0, 0, 1], 90)], complete=False, obj=7)


def test_reflection_rejected_with_object_named():
    refl = np.eye(4)
    refl[2, 2] = -1
    with pytest.raises(U6DError, match=r"object 3.*not a proper rotation"):
        SymmetrySpec.finite([refl], obj=3)


def test_rounded_rotation_is_reorthonormalised_with_warning():
    T = rot([0, 0, 1], 180)
    T[:3, :3] += 5e-5  # beyond 6-decimal rounding, below repair limit
    with pytest.warns(U6DWarning, match="re-orthonormalised"):
        spec = SymmetrySpec.finite([T], obj="mug")
    R = spec.R[1]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_zero_axis_rejected():
    with pytest.raises(U6DError, match="non-zero"):
        SymmetrySpec.continuous([0, 0, 0], obj=1)


def test_flip_must_preserve_axis_line():
    with pytest.raises(U6DError, match="axis line"):
        SymmetrySpec.continuous([0, 0, 1], discrete=[rot([1, 1, 0], 90)])
    shifted = rot([1, 0, 0], 180)
    shifted[:3, 3] = [0.05, 0, 0]  # moves the axis off itself
    with pytest.raises(U6DError, match="axis line"):
        SymmetrySpec.continuous([0, 0, 1], discrete=[shifted])


def test_lmo_transforms_read_as_c2():
    for row in (EGGBOX, GLUE):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # within rounding: no warning
            spec = SymmetrySpec.from_bop({"symmetries_discrete": [row]}, obj=10)
        assert spec.group_name == "C2"
        np.testing.assert_allclose(spec.t[1], np.array(row)[[3, 7, 11]] / 1000, atol=1e-9)


@pytest.mark.parametrize("bop_compat", [False, True])
def test_elements_match_bop_discretisation(bop_compat):
    """Transcription of bop_toolkit_lib.misc.get_symmetry_transformations."""
    axis, offset = np.array([0.0, 0.0, 1.0]), np.array([0.01, 0.02, 0.0])
    flip = rot([1, 0, 0], 180)
    flip[:3, 3] = 2 * np.array([0, 0.02, 0.0])  # a flip about the x-line through the axis
    spec = SymmetrySpec.continuous(axis, offset, discrete=[flip])
    R, t = spec.elements(bop_compat=bop_compat)
    count = int(np.ceil(np.pi / 0.01))
    step = 2.0 * np.pi / count
    disc = [(np.eye(3), np.zeros(3)), (spec.R[1], spec.t[1])]
    cont = []
    for i in range(0, count):  # the toolkit (cea62d6) includes the angle 0 too
        Rc = rotation_about_axis(axis, i * step)
        cont.append((Rc, -Rc @ spec.axis_point + spec.axis_point))
    ref = [(Rc @ Rd, Rc @ td + tc) for Rd, td in disc for Rc, tc in cont]
    assert len(R) == len(ref) == count * 2
    np.testing.assert_allclose(R, np.array([r for r, _ in ref]), atol=1e-12)
    np.testing.assert_allclose(t, np.array([x for _, x in ref]), atol=1e-12)


def test_elements_steps_and_sphere():
    cyl = SymmetrySpec.continuous([0, 0, 1])
    R, _ = cyl.elements(continuous_steps=30)
    assert len(R) == 30
    assert np.allclose(np.sort(rotation_angle(R))[:2], [0, 2 * np.pi / 30])
    Rs, ts = SymmetrySpec.sphere([0.1, 0, 0]).elements(continuous_steps=8)
    moved = np.einsum("kij,j->ki", Rs, [0.1, 0, 0]) + ts
    np.testing.assert_allclose(moved, [[0.1, 0, 0]] * len(Rs), atol=1e-12)


@given(st.integers(0, 2**31))
@settings(max_examples=25, deadline=None)
def test_group_closed_and_fixes_a_point(seed):
    """A finite group built anywhere in space has a common fixed point; closure holds."""
    rng = np.random.default_rng(seed)
    c = rng.normal(size=3) * 0.05
    gens = []
    for g in (rot([0, 0, 1], 90), rot([1, 0, 0], 180)):
        g = g.copy()
        g[:3, 3] = c - g[:3, :3] @ c
        gens.append(g)
    spec = SymmetrySpec.finite(gens, generators=True)
    assert spec.group_name == "D4"
    np.testing.assert_allclose(np.einsum("kij,j->ki", spec.R, c) + spec.t, [c] * 8, atol=1e-9)
