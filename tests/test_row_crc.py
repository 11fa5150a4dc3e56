"""armnet.row_crc: the vectorised row checksum equals zlib.crc32 of every row (any length, empty, many chunks)."""

from __future__ import annotations

import zlib

import numpy as np

from armnet import row_crc


def test_rows_checksums_equal_zlib(monkeypatch):
    rng = np.random.default_rng(3)
    monkeypatch.setattr(row_crc, "CHUNK_ROWS", 7)  # several passes, a short last one
    for n, length in ((0, 108), (1, 108), (20, 3), (500, 108)):
        raw = rng.integers(0, 256, (n, length), dtype=np.uint8)
        want = np.array([zlib.crc32(r.tobytes()) for r in raw], dtype=np.uint32)
        np.testing.assert_array_equal(row_crc.crc32_rows(raw), want)
    raw = np.zeros((3, 108), np.uint8)
    raw[1, 50] ^= 1  # one flipped bit changes that row's checksum only
    c = row_crc.crc32_rows(raw)
    assert c[0] == c[2] != c[1]
