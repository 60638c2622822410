"""toolkit_sort replays the toolkit's ``sorted(..., key=score, reverse=True)`` exactly."""

from __future__ import annotations

import json

import numpy as np

from u6d_bench.evaluation.toolkit_sort import group_lists, nan_groups, toolkit_sorted

CHOICES = [0.3, 0.5, 0.7, 0.9, float("nan"), float("inf"), -float("inf"), -1.0]


def _toolkit(rows: np.ndarray, score: np.ndarray) -> list[int]:
    """The toolkit's own code on its own data: dicts, scores through its errors JSON."""
    ests = [{"est_id": int(r), "score": float(score[r])} for r in rows]
    ests = json.loads(json.dumps(ests))  # eval_calc_errors.py -> eval_calc_scores.py
    return [e["est_id"] for e in sorted(ests, key=lambda x: x["score"], reverse=True)]


def test_equals_the_toolkits_sort_nan_included():
    rng = np.random.default_rng(3)
    differs_from_vectorised = 0
    for n in list(range(1, 40)) + [63, 64, 65, 130, 300]:
        for _ in range(20):
            score = rng.choice(CHOICES, size=n + 5)
            rows = rng.permutation(n + 5)[:n]  # a list order that is not the row order
            got = toolkit_sorted(rows, score).tolist()
            assert got == _toolkit(rows, score)
            vec = rows[np.lexsort((np.arange(n), -score[rows]))].tolist()
            differs_from_vectorised += got != vec
            if not np.isnan(score[rows]).any():  # the vectorised paths' claim
                assert got == vec
    assert differs_from_vectorised > 100  # NaN is not "ranked last": the replay matters


def test_group_lists_keep_the_list_order():
    code = np.array([2, 1, 2, 0, 1, 2])
    rows = np.array([10, 11, 12, 13, 14, 15])
    score = np.array([0.5, np.nan, 0.2, 0.1, 0.3, 0.4])
    which = nan_groups(code, score)
    assert which.tolist() == [1]
    got = group_lists(code[::-1], rows[::-1], np.array([1, 2]))
    assert {k: v.tolist() for k, v in got.items()} == {1: [14, 11], 2: [15, 12, 10]}
