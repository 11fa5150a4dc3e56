"""Fuzzing the stream parser: over 10^5 random, garbage-laced and mutated byte streams, no exception escapes,
and every record it emits is one the stream really contained."""

from __future__ import annotations

import os
import random

import pytest

from hypothesis import given, settings
from hypothesis import strategies as st

from armnet.fastrak.codec import Layout, Readback, Record, StreamParser, cached_layout

# (output list, binary): ASCII and binary lists ending in CR LF or a space, as every known host uses them
TERMINATED = [((2, 4, 1), False), ((0, 2, 0, 0, 11, 1), False), ((2, 11, 16, 1), False), ((52, 54, 1), False),
              ((2, 11, 1), True), ((2, 11, 0), True), ((2, 4, 16, 1), True), ((52, 61, 50), True)]
# without a terminator the framing is ambiguous (a truncated record plus the next bytes can be a well-formed
# record): for these only the weaker property holds, that every emitted record's bytes are in the stream
UNTERMINATED = [((2, 4), True), ((2, 11), False)]
CONFIGS = TERMINATED + UNTERMINATED
STATUS = " " * 8 + "xyAk"


def random_values(rng: random.Random, items) -> dict[int, tuple[float, ...]]:
    v = {}
    for i in items:
        code = Layout.code_of(i)
        if code in (2, 3):
            v[code] = tuple(round(rng.uniform(-120, 120), 2) for _ in range(3))
        elif code == 4:
            v[code] = (round(rng.uniform(-180, 180), 2), round(rng.uniform(-90, 90), 2),
                       round(rng.uniform(-180, 180), 2))
        elif code == 11:
            q = [rng.gauss(0, 1) for _ in range(4)]
            n = sum(x * x for x in q) ** 0.5
            v[code] = tuple(round(x / n, 4) for x in q)
        elif code == 16:
            v[code] = (float(rng.randrange(2)),)
    return v


def record_pool(rng: random.Random, items, binary, n=300) -> list[tuple[bytes, tuple]]:
    layout = Layout(items, binary)
    pool = []
    for _ in range(n):
        station = rng.randrange(1, 5)
        values = random_values(rng, items)
        data = layout.encode(station, rng.choice(STATUS), values)
        rec = layout.decode(data)  # what the bytes say (binary: float32-rounded)
        pool.append((data, (rec.station, rec.status, rec.values)))
    return pool


def parse(parser: StreamParser, data: bytes, rng: random.Random) -> list:
    out, i = [], 0
    while i < len(data):  # random chunking exercises the incremental paths
        j = min(len(data), i + rng.choice((1, 7, 64, 4096)))
        out += parser.feed(data[i:j])
        i = j
    return out + parser.flush_idle()


SEPARATORS = {c: [b for b in range(256) if b not in (c, 0x30, 0x32)] for c in range(256)}


def key(rec: Record) -> tuple:
    return rec.station, rec.status, rec.values


def test_garbage_laced_streams_give_back_exactly_the_intact_records():
    rng = random.Random(1)
    pools = {cfg: record_pool(rng, *cfg) for cfg in TERMINATED}
    n_streams = 60_000
    for n in range(n_streams):
        items, binary = cfg = TERMINATED[n % len(TERMINATED)]
        pool = pools[cfg]
        pieces, inserted, confirmable = [], [], []
        kinds = rng.choices(("record", "garbage", "truncated"), weights=(5, 2, 1), k=rng.randrange(0, 9))
        for k, kind in enumerate(kinds):
            if kind == "record":
                data, rec = rng.choice(pool)
                pieces.append(data)
                inserted.append(rec)
                confirmable.append(kinds[k + 1] == "record" if k + 1 < len(kinds) else True)
            elif kind == "garbage":
                pieces.append(rng.randbytes(rng.randrange(1, 60)))
            else:
                data, _ = rng.choice(pool)
                k = rng.randrange(1, len(data))
                # one byte that cannot continue the cut record the way it went on (else it is not cut at all)
                # and cannot start a header
                sep = rng.choice(SEPARATORS[data[k]])
                pieces.append(data[:k] + bytes([sep]))
        stream = b"".join(pieces)
        out = parse(StreamParser(binary, {s: items for s in range(1, 5)}, readback_kinds="E"), stream, rng)
        got = [key(r) for r in out if isinstance(r, Record)]
        assert not any(isinstance(r, Readback) for r in out), (stream, out)
        # every emitted record is one that was put in, in order
        it = iter(inserted)
        assert all(any(g == x for x in it) for g in got), (stream, got, inserted)
        if cached_layout(items, binary).terminated:
            assert got == inserted, (stream, got, inserted)  # CR LF lists: nothing intact is lost either
        else:  # a space-terminated record needs the next record (or silence) to confirm it
            must = [r for r, c in zip(inserted, confirmable) if c]
            it = iter(got)
            assert all(any(m == g for g in it) for m in must), (stream, got, must)


def mutate(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randrange(1, 6)):
        op = rng.randrange(4)
        if not b:
            break
        i = rng.randrange(len(b))
        if op == 0:
            b[i] = rng.randrange(256)                                  # flip a byte
        elif op == 1:
            b[i:i] = rng.randbytes(rng.randrange(1, 20))               # insert noise
        elif op == 2:
            del b[i:i + rng.randrange(1, 40)]                          # drop a span (read overrun)
        else:
            j = rng.randrange(len(b))
            b[i:i] = b[j:j + rng.randrange(1, 60)]                     # duplicate a span
    return bytes(b)


def test_mutated_streams_never_yield_a_record_the_bytes_do_not_hold():
    """After bit flips, drops, insertions and duplications the parser may not know which values were meant,
    but each record it emits must be an intact record's exact bytes at that point of the stream, in order."""
    rng = random.Random(2)
    pools = {cfg: record_pool(rng, *cfg) for cfg in CONFIGS}
    n_streams = 45_000
    for n in range(n_streams):
        items, binary = cfg = CONFIGS[n % len(CONFIGS)]
        layout = cached_layout(items, binary)
        stream = mutate(rng, b"".join(d for d, _ in rng.choices(pools[cfg], k=rng.randrange(1, 8))))
        out = parse(StreamParser(binary, {s: items for s in range(1, 5)}, readback_kinds="E"), stream, rng)
        cursor = 0
        for rec in out:
            assert isinstance(rec, Record), (stream, rec)
            data = layout.encode(rec.station, rec.status, rec.values)
            at = stream.find(data, cursor)
            assert at >= 0, (stream, rec)
            cursor = at + len(data)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=400), st.sampled_from(CONFIGS))
def test_arbitrary_bytes_never_raise_and_never_make_records(data, cfg):
    items, binary = cfg
    parser = StreamParser(binary, {s: items for s in range(1, 5)}, readback_kinds="E")
    out = parser.feed(data) + parser.flush_idle()
    layout = cached_layout(items, binary)
    for rec in out:  # anything emitted must literally be in the bytes
        if isinstance(rec, Record):
            assert layout.encode(rec.station, rec.status, rec.values) in data


def test_mutated_windows_of_the_real_capture():
    """Real device bytes, cut at random places and damaged further: still only records the bytes hold."""
    path = os.environ.get("ARMNET_FASTRAK_CAPTURE")
    if not path or not os.path.exists(path):
        pytest.skip("ARMNET_FASTRAK_CAPTURE not set (path of the real FASTRAK ASCII capture)")
    data = open(path, "rb").read()
    items = (0, 2, 0, 0, 11, 1)
    layout = cached_layout(items, False)
    rng = random.Random(3)
    emitted = 0
    for _ in range(3000):
        start = rng.randrange(len(data) - 600)
        stream = mutate(rng, data[start:start + rng.randrange(50, 600)])
        out = parse(StreamParser(False, {s: items for s in range(1, 5)}, readback_kinds="E"), stream, rng)
        cursor = 0
        for rec in out:
            at = stream.find(layout.encode(rec.station, rec.status, rec.values), cursor)
            assert at >= 0, (stream, rec)
            cursor = at + layout.length
        emitted += len(out)
    assert emitted > 5000  # most of each window is intact and comes through
