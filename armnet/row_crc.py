"""CRC-32 (zlib's: reflected polynomial 0xEDB88320, initial and final XOR 0xFFFFFFFF) of many equal-length byte
rows at once, column by column in numpy: a take of hundreds of thousands of rows is checked without a Python
call per row, and every value equals ``zlib.crc32(row)``."""

from __future__ import annotations

import numpy as np

CHUNK_ROWS = 1 << 16  # rows per pass: the running CRCs and one byte column stay in cache


def _table() -> np.ndarray:
    c = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        c = np.where(c & 1, np.uint32(0xEDB88320) ^ (c >> np.uint32(1)), c >> np.uint32(1)).astype(np.uint32)
    return c


TABLE = _table()


def crc32_rows(raw: np.ndarray) -> np.ndarray:
    """``zlib.crc32`` of each row of ``raw`` (N, L) uint8, as (N,) uint32."""
    raw = np.asarray(raw, dtype=np.uint8)
    n, length = raw.shape
    out = np.empty(n, dtype=np.uint32)
    eight = np.uint32(8)
    for i0 in range(0, n, CHUNK_ROWS):
        block = np.ascontiguousarray(raw[i0:i0 + CHUNK_ROWS].T)  # (L, rows): one byte column after another
        crc = np.full(block.shape[1], 0xFFFFFFFF, dtype=np.uint32)
        idx = np.empty(block.shape[1], dtype=np.uint32)
        for j in range(length):
            np.bitwise_xor(crc, block[j], out=idx)
            np.bitwise_and(idx, 0xFF, out=idx)
            np.right_shift(crc, eight, out=crc)
            np.bitwise_xor(crc, TABLE[idx], out=crc)
        out[i0:i0 + CHUNK_ROWS] = crc ^ np.uint32(0xFFFFFFFF)
    return out
