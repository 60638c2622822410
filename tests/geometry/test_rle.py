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
