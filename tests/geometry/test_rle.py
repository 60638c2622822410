"""The numpy COCO RLE codec against pycocotools' own encode/decode (degenerate masks too)."""

from __future__ import annotations

import numpy as np
import pytest

from u6d_bench.geometry.rle import check_counts, decode_strings, encode_mask, mask_counts

mask_api = pytest.importorskip("pycocotools.mask")


def _masks():
    rng = np.random.default_rng(0)
    out = [np.zeros((1, 1), bool), np.ones((1, 1), bool), np.zeros((3, 7), bool),
           np.ones((5, 4), bool), np.eye(9, dtype=bool)]
    big = np.zeros((480, 640), bool)
    big[0, 0] = big[-1, -1] = True  # runs longer than 2^16: many 5-bit groups
    out.append(big)
    for _ in range(200):
        h, w = (int(v) for v in rng.integers(1, 70, 2))
        out.append(rng.random((h, w)) < rng.random())
    return out


def test_encode_is_pycocotools_encode_and_decode_inverts_it():
    masks = _masks()
    strings = []
    for m in masks:
        ref = mask_api.encode(np.asfortranarray(m.astype(np.uint8)))
        assert encode_mask(m) == {"counts": ref["counts"].decode(), "size": list(m.shape)}
        strings.append(ref["counts"])
    counts, offsets, bad = decode_strings(strings)
    assert not bad.any()
    for k, m in enumerate(masks):
        assert (counts[offsets[k]:offsets[k + 1]] == mask_counts(m)).all()
    sizes = np.array([m.shape for m in masks])
    assert not check_counts(counts, offsets, sizes).any()
    assert check_counts(counts, offsets, sizes[:, ::-1] + 1).all()  # wrong sizes


def test_malformed_strings_are_flagged_never_crash():
    counts, offsets, bad = decode_strings([b"", b"\x7f", b"1", b"o", b"P" * 8 + b"1", b"Q:"])
    assert bad.tolist() == [False, True, False, True, True, False]
    assert len(offsets) == 7
    c, o, _ = decode_strings([b"1"])
    assert check_counts(c, o, np.array([[1, 1]])).tolist() == [0]


def _decode_py(s: bytes) -> list[int] | None:
    """pycocotools' rleFrString, one character at a time (None: not a valid string)."""
    out, i = [], 0
    while i < len(s):
        x, k, more = 0, 0, True
        while more:
            if i >= len(s) or not 48 <= s[i] <= 111 or k >= 7:
                return None
            c = s[i] - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            i += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(out) > 2:
            x += out[-2]
        out.append(x)
    return out


@pytest.mark.parametrize("block", [1, 7, 100, 10**9])
def test_decode_in_blocks_is_the_character_by_character_decoder(block):
    """The vectorised decoder, in blocks of any size, against the plain loop: valid
    strings of random masks, random byte soup, cut-off and over-long values."""
    rng = np.random.default_rng(block)
    strings = [mask_api.encode(np.asfortranarray(m.astype(np.uint8)))["counts"]
               for m in _masks()[:60]]
    strings += [bytes(rng.integers(40, 120, int(rng.integers(0, 12))).tolist())
                for _ in range(80)]
    strings += [b"", b"P" * 8 + b"1", b"o", b"1o"]
    order = rng.permutation(len(strings))
    strings = [strings[i] for i in order]
    counts, offsets, bad = decode_strings(strings, block_chars=block)
    assert len(offsets) == len(strings) + 1 and bad.any() and not bad.all()
    for k, s in enumerate(strings):
        ref = _decode_py(s)
        assert bad[k] == (ref is None), s
        if ref is not None:
            assert counts[offsets[k]:offsets[k + 1]].tolist() == ref, s
