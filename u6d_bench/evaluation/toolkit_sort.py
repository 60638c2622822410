"""The BOP toolkit's score orderings replayed exactly, NaN scores included.

The toolkit orders estimates with ``sorted(lst, key=lambda x: x["score"], reverse=True)``
at several stages (``inout.load_bop_results``' per-image cap, ``eval_calc_errors.py``'s
top-n per object, ``pose_matching.match_poses``, ``score.calc_pose_detection_scores``).
With finite (or infinite) scores that is "score descending, list order on ties", which
the vectorised paths of :mod:`u6d_bench.evaluation.bop` compute with ``np.lexsort``.

A NaN score compares False with everything, and Python's sort (timsort) then yields an
order that depends on the input list's order and on the algorithm itself: it is not a
sort by any key, and sorting its output again may reorder it. It is deterministic,
though: calling Python's ``sorted`` with the same float keys on the same list order
gives the same permutation. The functions here do exactly that, on the lists the
toolkit builds at each stage (scores survive the errors JSON round trip bit for bit:
``json`` writes ``NaN``/``Infinity`` and reads them back as the same floats).
"""

from __future__ import annotations

import numpy as np


def toolkit_sorted(rows: np.ndarray, score: np.ndarray) -> np.ndarray:
    """``sorted(rows, key=score, reverse=True)`` as Python computes it.

    Parameters
    ----------
    rows : (n,) int
        Result rows in the order of the toolkit's list.
    score : (E,) float
        Score of every result row.

    Returns
    -------
    (n,) int
        ``rows`` reordered exactly as Python's ``sorted`` orders the toolkit's list
        (NaN keys included: the comparisons are the same float ``<``).
    """
    rows = np.asarray(rows, np.int64)
    keys = score[rows].tolist()  # Python floats, as the toolkit's float(...) / json keys
    perm = sorted(range(len(keys)), key=keys.__getitem__, reverse=True)
    return rows[np.asarray(perm, np.int64)] if perm else rows


def nan_groups(code: np.ndarray, score: np.ndarray) -> np.ndarray:
    """The group codes (of ``code``) that hold at least one NaN score (sorted, unique)."""
    return np.unique(code[np.isnan(score)])


def group_lists(code: np.ndarray, rows: np.ndarray, which: np.ndarray) -> dict[int, np.ndarray]:
    """Per group code in ``which`` its rows, in the order of ``rows`` (a list order)."""
    want = np.isin(code, which)
    sel_rows, sel_code = rows[want], code[want]
    order = np.argsort(sel_code, kind="stable")
    sc, sr = sel_code[order], sel_rows[order]
    cut = np.flatnonzero(np.r_[True, sc[1:] != sc[:-1]]) if len(sc) else np.zeros(0, np.int64)
    return {int(sc[a]): sr[a:b] for a, b in zip(cut, np.r_[cut[1:], len(sc)])}
