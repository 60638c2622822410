"""COCO run-length encoding (RLE) of binary masks, without pycocotools.

A COCO RLE lists the lengths of alternating runs of 0 and 1 over the mask read in
column-major (Fortran) order, starting with a run of 0s (possibly empty). The
*compressed* form (``{"counts": "<string>", "size": [h, w]}``, what pycocotools'
``mask.encode`` writes) stores each count, from the fourth on as the difference to the
count two places before, in 5-bit groups as characters ``48 + v`` (bit 0x20: another
group follows; bit 0x10 of the last group: negative). The *uncompressed* form (the BOP
toolkit's ``pycoco_utils.binary_mask_to_rle``) is the plain list of counts.

The validator (:mod:`u6d_bench.results.coco_json`) decodes every mask of a result file
at once (:func:`decode_strings`, vectorised over all characters) to check that each RLE
covers exactly its image; the baselines write their masks with :func:`encode_mask`.
"""

from __future__ import annotations

import numpy as np

#: a 32-bit count needs at most 7 groups of 5 bits (pycocotools' counts are uint32)
MAX_GROUPS = 7


def mask_counts(mask: np.ndarray) -> np.ndarray:
    """The uncompressed COCO counts of a boolean (H, W) mask.

    Returns
    -------
    (n,) int64
        Run lengths in column-major order, the first a run of 0s (0 when the mask's first
        pixel is set), summing to H x W (the BOP toolkit's ``binary_mask_to_rle``).
    """
    flat = np.asarray(mask, dtype=bool).ravel(order="F")
    if flat.size == 0:
        return np.zeros(0, np.int64)
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).astype(np.int64)
    return np.concatenate([[0], counts]) if flat[0] else counts


def counts_to_string(counts: np.ndarray) -> str:
    """The compressed COCO string of uncompressed counts (pycocotools' ``rleToString``)."""
    c = np.asarray(counts, dtype=np.int64)
    x = c.copy()
    x[3:] = c[3:] - c[1:-2]  # from the fourth count on: the difference two places back
    out = []
    for v in x.tolist():
        more = True
        while more:
            g = v & 0x1F
            v >>= 5
            more = not ((v == 0 and not (g & 0x10)) or (v == -1 and (g & 0x10)))
            out.append(chr(48 + (g | (0x20 if more else 0))))
    return "".join(out)


def encode_mask(mask: np.ndarray) -> dict:
    """A boolean (H, W) mask as a compressed COCO RLE (``{"counts": str, "size": [H, W]}``),
    byte-identical to ``pycocotools.mask.encode`` (counts decoded to ``str``)."""
    mask = np.asarray(mask, dtype=bool)
    return {"counts": counts_to_string(mask_counts(mask)), "size": [int(mask.shape[0]),
                                                                    int(mask.shape[1])]}


def decode_strings(strings: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode many compressed COCO count strings at once.

    Parameters
    ----------
    strings : list of bytes
        One compressed ``counts`` per mask (ASCII).

    Returns
    -------
    counts : (N,) int64
        Every mask's counts, concatenated (mask ``k``'s are ``counts[offsets[k]:
        offsets[k + 1]]``); values as pycocotools reads them, before its cast to uint32.
    offsets : (M + 1,) int64
    bad : (M,) bool
        Strings that are no valid encoding: a character outside ``'0'..'o'``, a value
        cut off at the end, or one longer than :data:`MAX_GROUPS` groups.
    """
    m = len(strings)
    lens = np.fromiter((len(s) for s in strings), dtype=np.int64, count=m)
    buf = np.frombuffer(b"".join(strings), dtype=np.uint8).astype(np.int64) - 48
    owner = np.repeat(np.arange(m), lens)
    bad = np.zeros(m, bool)
    badc = (buf < 0) | (buf > 63)
    np.logical_or.at(bad, owner[badc], True)
    buf = np.where(badc, 0, buf)
    end = (buf & 0x20) == 0  # last group of a value
    ends_at = np.cumsum(lens)
    last = ends_at[lens > 0] - 1
    cut = ~end[last]  # the string's last character announces another group
    bad[np.flatnonzero(lens > 0)[cut]] = True
    end[last] = True  # values never run across strings (the string is flagged anyway)
    n_vals = int(end.sum())
    gid = np.cumsum(end) - end  # value index of each character
    start = np.flatnonzero(np.concatenate([[True], end[:-1]]))  # first char of each value
    k = np.arange(len(buf)) - start[gid]
    long = k >= MAX_GROUPS
    np.logical_or.at(bad, owner[long], True)
    k = np.where(long, 0, k)
    x = np.zeros(n_vals, np.int64)
    np.add.at(x, gid, (buf & 0x1F) << (5 * k))
    vlen = np.diff(np.concatenate([start, [len(buf)]]))
    neg = (buf[np.flatnonzero(end)] & 0x10) != 0
    x = np.where(neg, x - (np.int64(1) << (5 * np.minimum(vlen, MAX_GROUPS))), x)
    vowner = owner[start] if len(buf) else np.zeros(0, np.int64)
    per = np.bincount(vowner, minlength=m).astype(np.int64)
    offsets = np.concatenate([[0], np.cumsum(per)])
    pos = np.arange(n_vals) - offsets[vowner]  # index of the value within its string
    # counts[j] = x[j] + counts[j - 2] for j > 2: a running sum per string and parity,
    # starting at j = 1 (odd) and j = 2 (even); j = 0 stays as it is.
    counts = x.copy()
    chain = pos >= 1
    key = vowner[chain] * 2 + (pos[chain] % 2)
    order = np.lexsort((pos[chain], key))
    xs = x[chain][order]
    cs = np.cumsum(xs)
    ks = key[order]
    first = np.concatenate([[True], ks[1:] != ks[:-1]]) if len(ks) else np.zeros(0, bool)
    base = np.maximum.accumulate(np.where(first, np.arange(len(ks)), 0)) if len(ks) else ks
    run = cs - cs[base] + xs[base]
    sub = np.empty(len(xs), np.int64)
    sub[order] = run
    counts[chain] = sub
    return counts, offsets, bad


def check_counts(counts: np.ndarray, offsets: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Which masks' counts are not a valid RLE of their size.

    Parameters
    ----------
    counts, offsets : as :func:`decode_strings` returns (or built from count lists).
    sizes : (M, 2) int
        Each mask's [h, w].

    Returns
    -------
    (M,) int8
        0 valid; 1 a negative or too large count; 2 the counts do not sum to h x w.
    """
    m = len(offsets) - 1
    out = np.zeros(m, np.int8)
    per = np.diff(offsets)
    owner = np.repeat(np.arange(m), per)
    wrong = (counts < 0) | (counts >= 2**32)
    np.maximum.at(out, owner[wrong], 1)
    total = np.bincount(owner, weights=np.clip(counts, 0, 2**32).astype(np.float64),
                        minlength=m)
    hw = np.prod(np.asarray(sizes, np.float64).reshape(m, 2), axis=1)
    out[(out == 0) & (total != hw)] = 2
    return out
