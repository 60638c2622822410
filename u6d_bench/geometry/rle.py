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


#: characters decoded per block by :func:`decode_strings` (bounds its temporaries:
#: about 10 int64 arrays of this length, 320 MB)
DECODE_BLOCK_CHARS = 4 * 1024**2


def decode_strings(strings: list[bytes], block_chars: int = DECODE_BLOCK_CHARS
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode many compressed COCO count strings at once.

    Parameters
    ----------
    strings : list of bytes
        One compressed ``counts`` per mask (ASCII).
    block_chars : int
        The strings are decoded in blocks of about this many characters (whole strings;
        the result does not depend on it), so memory stays bounded for any file.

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
    ends = np.cumsum(lens)
    parts, cuts = [], [0]
    while cuts[-1] < m:  # [cuts[-1], j): whole strings, at least one, ~block_chars
        j = int(np.searchsorted(ends, (ends[cuts[-1] - 1] if cuts[-1] else 0) + block_chars,
                                side="right"))
        cuts.append(max(j, cuts[-1] + 1))
    for a, b in zip(cuts[:-1], cuts[1:]):
        parts.append(_decode_block(strings[a:b], lens[a:b]))
    if not parts:
        return np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, bool)
    counts = np.concatenate([c for c, _, _ in parts])
    per = np.concatenate([np.diff(o) for _, o, _ in parts])
    offsets = np.concatenate([[0], np.cumsum(per)]).astype(np.int64)
    return counts, offsets, np.concatenate([bd for _, _, bd in parts])


def _segmented_cumsum(x: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Cumulative sums of ``x`` restarting where ``first`` is True (int64, exact)."""
    cs = np.cumsum(x)
    base = np.maximum.accumulate(np.where(first, np.arange(len(x)), 0))
    return cs - cs[base] + x[base]


def _decode_block(strings: list[bytes], lens: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`decode_strings` of one block: every character at once, no Python loop."""
    m = len(strings)
    buf = np.frombuffer(b"".join(strings), dtype=np.uint8).astype(np.int64) - 48
    owner = np.repeat(np.arange(m), lens)
    bad = np.zeros(m, bool)
    badc = (buf < 0) | (buf > 63)
    bad[owner[badc]] = True  # set, not accumulated: repeated indices are fine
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
    bad[owner[long]] = True
    k = np.where(long, 0, k)
    # a value is the sum of its groups' bits: < 2**35, exact in float64, so a weighted
    # bincount (one pass) instead of np.add.at (unbuffered, ~20x slower)
    x = np.bincount(gid, weights=((buf & 0x1F) << (5 * k)).astype(np.float64),
                    minlength=n_vals).astype(np.int64)
    vlen = np.diff(np.concatenate([start, [len(buf)]]))
    neg = (buf[np.flatnonzero(end)] & 0x10) != 0
    x = np.where(neg, x - (np.int64(1) << (5 * np.minimum(vlen, MAX_GROUPS))), x)
    vowner = owner[start] if len(buf) else np.zeros(0, np.int64)
    per = np.bincount(vowner, minlength=m).astype(np.int64)
    offsets = np.concatenate([[0], np.cumsum(per)])
    pos = np.arange(n_vals) - offsets[vowner]  # index of the value within its string
    # counts[j] = x[j] + counts[j - 2] for j > 2: a running sum per string and parity,
    # starting at j = 1 (odd) and j = 2 (even); j = 0 stays as it is. The values of one
    # parity are already in (string, position) order: no sort is needed.
    counts = x.copy()
    for parity in (1, 0):
        idx = np.flatnonzero((pos >= 1) & (pos % 2 == parity))
        if len(idx):
            o = vowner[idx]
            first = np.concatenate([[True], o[1:] != o[:-1]])
            counts[idx] = _segmented_cumsum(x[idx], first)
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
