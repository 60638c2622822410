"""Transposed rotations and inverted poses are found and named, never repaired (issue 25
§4), on the real LM-O scene 2 GT (tests/data/evaluation, BOP's LM-O, CC BY 4.0)."""

import numpy as np
import pytest

from tests.evaluation.lmo import cached_lmo_bundle
from u6d_bench.records import ResultTable
from u6d_bench.results import validate_file, write_results
from u6d_bench.results.conventions import (
    KIND_BEHIND,
    KIND_INVERTED,
    KIND_OUTSIDE,
    KIND_TRANSPOSED,
    pose_convention_problems,
)

KINDS = {KIND_BEHIND, KIND_OUTSIDE, KIND_INVERTED, KIND_TRANSPOSED}


@pytest.fixture(scope="module")
def bundle():
    return cached_lmo_bundle()


def _table(bundle, R, t_m, seed=0):
    gt = bundle.gt
    n = len(gt)
    return ResultTable(scene_id=gt.scene_id, im_id=gt.im_id, obj_id=gt.obj_id,
                       score=np.random.default_rng(seed).uniform(0.1, 1, n), R=R, t_m=t_m,
                       time_s=np.full(n, 0.1), line=np.arange(2, n + 2))


def _noisy(bundle, seed=0):
    """A decent method: GT rotated by ~3 degrees, moved by ~5 mm."""
    from scipy.spatial.transform import Rotation

    gt = bundle.gt
    rng = np.random.default_rng(seed)
    dR = Rotation.from_rotvec(rng.normal(0, np.radians(3), (len(gt), 3))).as_matrix()
    return gt.R @ dR, gt.t_m + rng.normal(0, 0.005, gt.t_m.shape)


def _found(problems):
    return {p.kind: p for p in problems if p.kind in KINDS}


def test_a_right_file_and_a_poor_one_get_no_convention_warning(bundle):
    R, t = _noisy(bundle)
    assert _found(pose_convention_problems(_table(bundle, R, t), bundle)) == {}
    from scipy.spatial.transform import Rotation

    # a poor method (random rotations, t off by 5 cm) is poor, not transposed
    n = len(bundle.gt)
    rng = np.random.default_rng(3)
    R = Rotation.random(n, random_state=4).as_matrix()
    t = bundle.gt.t_m + rng.normal(0, 0.05, (n, 3))
    assert _found(pose_convention_problems(_table(bundle, R, t), bundle)) == {}


def test_transposed_rotations_are_named_with_their_share(bundle, tmp_path):
    R, t = _noisy(bundle)
    n = len(R)
    flip = np.zeros(n, bool)
    flip[: n // 4] = True  # a quarter of the rows column-major
    R_file = np.where(flip[:, None, None], np.transpose(R, (0, 2, 1)), R)
    found = _found(pose_convention_problems(_table(bundle, R_file, t), bundle))
    assert set(found) == {KIND_TRANSPOSED}
    p = found[KIND_TRANSPOSED]
    k = int(p.message.split(" of ")[0].replace(",", ""))
    # LM-O's GT rotations turn by 95-177 deg; near 180 deg R^T is close to R and the row
    # cannot tell: every flipped ape row turning less than 150 deg must be counted
    gt_R = bundle.gt.R
    angle = np.degrees(np.arccos(np.clip((np.trace(gt_R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    clear = flip & (bundle.gt.obj_id == 1) & (angle < 150)
    assert clear.sum() >= 20 and clear.sum() <= k <= flip.sum()
    assert f"of {n} rows" in p.message and "column-major" in p.message
    assert "row-major" in p.fix and p.line == 2
    # through validate_file: a warning, the rows kept exactly as written
    path = write_results(tmp_path / "r.csv", _table(bundle, R_file, t))
    report = validate_file(path, bundle=bundle)
    assert report.ok and KIND_TRANSPOSED in report.counts()
    assert np.allclose(report.table.R_raw, R_file, atol=1e-6)


def test_inverted_poses_are_named_from_the_file_and_against_gt(bundle, tmp_path):
    R, t = _noisy(bundle)
    Rt = np.transpose(R, (0, 2, 1))
    t_inv = -np.einsum("nij,nj->ni", Rt, t)  # the camera in the model frame
    table = _table(bundle, Rt, t_inv)
    found = _found(pose_convention_problems(table, bundle))
    assert KIND_INVERTED in found and KIND_TRANSPOSED not in found
    assert "R' = R^T, t' = -R^T t" in found[KIND_INVERTED].fix
    n_behind = int((t_inv[:, 2] <= 0).sum())
    if n_behind:  # LM-O's model frames: some cameras sit below the object's origin
        assert found[KIND_BEHIND].message.startswith(f"{n_behind} of {len(t)} rows")
    # from the file alone (no split): only what t_z says
    alone = _found(pose_convention_problems(table, None))
    assert set(alone) == ({KIND_BEHIND} if n_behind else set())
    path = write_results(tmp_path / "inv.csv", table)
    report = validate_file(path, bundle=bundle)
    assert report.ok and KIND_INVERTED in report.counts()
    assert np.allclose(report.table.t_mm, t_inv * 1000.0, atol=1e-3)


def test_centres_outside_every_image_are_named(bundle):
    R, t = _noisy(bundle)
    t_far = t.copy()
    t_far[:, 0] += 3.0  # 3 m to the side: far outside a 640 px image at ~1 m
    found = _found(pose_convention_problems(_table(bundle, R, t_far), bundle))
    assert KIND_OUTSIDE in found
    assert found[KIND_OUTSIDE].message.startswith(f"{len(t)} of {len(t)} rows (100.0 %)")


def test_the_docstring_example_runs():
    import doctest

    import u6d_bench.results.conventions as mod

    assert doctest.testmod(mod).failed == 0
