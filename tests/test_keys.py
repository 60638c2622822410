"""Packed key rows (u6d_bench.keys) against np.unique(axis=0), which they replace."""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.evaluation.match import group_codes
from u6d_bench.keys import key_codes, pack_keys

I64 = np.iinfo(np.int64)


def _reference(*arrays):
    arrs = [np.asarray(a, np.int64) for a in arrays]
    arrs = [a[:, None] if a.ndim == 1 else a for a in arrs]
    both = np.concatenate(arrs)
    _, first, code = np.unique(both, axis=0, return_index=True, return_inverse=True)
    code = code.reshape(-1)
    bounds = np.cumsum([0] + [len(a) for a in arrs])
    return [code[a:b] for a, b in zip(bounds[:-1], bounds[1:])], first


def _check(*arrays):
    ref, ref_first = _reference(*arrays)
    codes, first = key_codes(*arrays, return_index=True)
    assert len(codes) == len(arrays)
    for c, r in zip(codes, ref):
        assert c.dtype == np.int64
        np.testing.assert_array_equal(c, r)
    np.testing.assert_array_equal(first, ref_first)
    for c, r in zip(key_codes(*arrays), ref):  # without return_index: the same codes
        np.testing.assert_array_equal(c, r)


def _random_keys(rng, n, k, high, low=0):
    return rng.integers(low, high, size=(n, k), dtype=np.int64)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("high", [3, 1000, 2**20, 2**21, 2**40])
def test_codes_equal_np_unique_on_random_keys(seed, high):
    rng = np.random.default_rng(seed)
    gt = _random_keys(rng, int(rng.integers(0, 300)), 3, high)
    est = np.concatenate([gt[rng.integers(0, len(gt), 200)] if len(gt) else gt,
                          _random_keys(rng, 100, 3, high)])
    rng.shuffle(est)
    _check(gt, est)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_codes_equal_np_unique_for_any_column_count_and_negative_ids(k):
    rng = np.random.default_rng(k)
    _check(_random_keys(rng, 500, k, 50, low=-50), _random_keys(rng, 50, k, 60, low=-40))


@pytest.mark.parametrize("arrays", [
    (np.zeros((0, 3), np.int64), np.zeros((0, 3), np.int64)),        # nothing at all
    (np.zeros((0, 3), np.int64), np.array([[1, 2, 3], [1, 2, 3]])),  # no GT
    (np.array([[1, 2, 3]]), np.zeros((0, 3), np.int64)),             # no estimates
    (np.array([[7, 7, 7]] * 5), np.array([[7, 7, 7]] * 3)),          # one key only
    (np.zeros(0, np.int64), np.array([4, 4, 1])),                    # 1-D, one empty
    (np.array([0, 5, 5, 2]), np.array([2, 9])),                      # 1-D keys
    (np.array([[0, 0, 0], [I64.max, I64.max, I64.max]]),             # ranges overflow:
     np.array([[I64.min, 0, I64.max]])),                              # the fallback
    (np.array([[0, 2**62, 1]]), np.array([[0, 0, 1], [1, 2**62, 0]])),  # 63 + 1 bits
    (np.array([[2**40, 3, 2**21]]), np.array([[2**40 + 1, 0, 0]])),     # fits, offset
])
def test_codes_equal_np_unique_on_degenerate_keys(arrays):
    _check(*arrays)


def test_pack_keys_sorts_like_the_rows_and_says_when_it_cannot():
    rng = np.random.default_rng(0)
    rows = _random_keys(rng, 400, 3, 2**19, low=-2**19)
    (packed,) = pack_keys(rows)
    order = np.lexsort(rows.T[::-1])
    assert (np.diff(packed[order]) >= 0).all()
    same = (rows[:, None] == rows[None]).all(-1)
    np.testing.assert_array_equal(packed[:, None] == packed[None], same)
    assert pack_keys(np.array([[0, 0], [I64.max, 1]])) is None  # 63 + 1 bits
    assert [p.tolist() for p in pack_keys(np.zeros((0, 3)), np.zeros((0, 3)))] == [[], []]


def test_group_codes_keep_their_answer():
    rng = np.random.default_rng(3)
    gt, est = _random_keys(rng, 100, 3, 2**30), _random_keys(rng, 80, 3, 2**30)
    est[:40] = gt[:40]
    ref, _ = _reference(gt, est)
    for c, r in zip(group_codes(gt, est), ref):
        np.testing.assert_array_equal(c, r)
