"""Integer key rows (scene_id, im_id, obj_id) packed into one int64 each, in one place.

Grouping rows of ids with ``np.unique(axis=0)`` sorts a structured view of the rows,
which costs more than every metric together on a file with many estimates per GT
instance. Packing each row into one int64 (every column shifted to start at 0 and given
just the bits its range needs, the first column most significant) keeps the rows'
lexicographic order, so a 1-D ``np.unique`` on the packed values gives the same codes,
the same order and the same first-occurrence indices, many times faster. Where the
ranges together need more than 63 bits the functions fall back to ``np.unique(axis=0)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["key_codes", "pack_keys"]

#: Packed values stay non-negative int64.
_MAX_BITS = 63


def _rows(keys) -> np.ndarray:
    a = np.asarray(keys, dtype=np.int64)
    return a[:, None] if a.ndim == 1 else a


def pack_keys(*keys) -> list[np.ndarray] | None:
    """One int64 per key row, packed alike across several arrays of rows.

    Parameters
    ----------
    *keys : (n_i, k) or (n_i,) int arrays
        Rows of ids, the same number of columns ``k`` in each array.

    Returns
    -------
    list of (n_i,) int64, or None
        Equal rows get equal values, and the values sort as the rows do
        (lexicographically, first column most significant). None where the columns'
        ranges together need more than 63 bits.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.keys import pack_keys
    >>> gt = np.array([[1, 0, 5], [0, 2, 5]])  # (scene_id, im_id, obj_id)
    >>> est = np.array([[0, 2, 5], [1, 0, 1]])
    >>> [p.tolist() for p in pack_keys(gt, est)]
    [[36, 20], [20, 32]]
    """
    arrs = [_rows(k) for k in keys]
    if not arrs:
        return []
    both = np.concatenate(arrs) if len(arrs) > 1 else arrs[0]
    if len(both) == 0:
        return [np.zeros(0, np.int64) for _ in arrs]
    lo, hi = both.min(axis=0), both.max(axis=0)
    # Python ints: max - min of int64 columns may not fit in an int64
    widths = [max(int(h) - int(m), 0).bit_length() for m, h in zip(lo.tolist(), hi.tolist())]
    if sum(widths) > _MAX_BITS:
        return None
    packed = np.zeros(len(both), dtype=np.int64)
    for j, w in enumerate(widths):
        packed = (packed << w) | (both[:, j] - lo[j])
    out, s = [], 0
    for a in arrs:
        out.append(packed[s : s + len(a)])
        s += len(a)
    return out


def key_codes(*keys, return_index: bool = False):
    """Compact codes 0..m-1 of key rows, shared across several arrays of rows.

    The same as ``np.unique(np.concatenate(keys), axis=0, return_inverse=True)``: codes
    number the distinct rows in lexicographic order.

    Parameters
    ----------
    *keys : (n_i, k) or (n_i,) int arrays
        Rows of ids (e.g. (scene_id, im_id, obj_id) of GT and of estimates).
    return_index : bool
        Also return, per code, the index of its first row in the concatenated arrays
        (as ``np.unique``'s ``return_index``).

    Returns
    -------
    list of (n_i,) int64
        The code of each row, one array per input array; with ``return_index`` a tuple
        (that list, (m,) int64 first indices).

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.keys import key_codes
    >>> gt = np.array([[0, 1, 5], [0, 2, 5]])
    >>> est = np.array([[0, 2, 5], [0, 2, 5], [3, 0, 1]])
    >>> [c.tolist() for c in key_codes(gt, est)]
    [[0, 1], [1, 1, 2]]
    """
    arrs = [_rows(k) for k in keys]
    n = [len(a) for a in arrs]
    if sum(n) == 0:
        codes = [np.zeros(0, np.int64) for _ in arrs]
        return (codes, np.zeros(0, np.int64)) if return_index else codes
    packed = pack_keys(*arrs)
    if packed is not None:
        flat = np.concatenate(packed) if len(packed) > 1 else packed[0]
        # return_index is a run-time bool; numpy's overloads want a Literal
        res = np.unique(flat, return_index=return_index, return_inverse=True)  # type: ignore[call-overload]
    else:
        both = np.concatenate(arrs) if len(arrs) > 1 else arrs[0]
        res = np.unique(both, axis=0, return_index=return_index,  # type: ignore[call-overload]
                        return_inverse=True)
    code = np.asarray(res[-1], dtype=np.int64).reshape(-1)
    out, s = [], 0
    for k in n:
        out.append(code[s : s + k])
        s += k
    if return_index:
        return out, np.asarray(res[1], dtype=np.int64)
    return out
