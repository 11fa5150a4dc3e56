"""Strict, bounded parsing (issue rows 2-4): out-of-range values are damage in every format, a cut-short readback
never swallows the data record after it, and resync costs time linear in the input."""

from __future__ import annotations

import time

import pytest

from armnet.fastrak.codec import Layout, StreamParser

ASCII_LISTS = [(2, 4, 1), (2, 11, 1), (0, 2, 0, 0, 11, 1), (52, 54, 1), (52, 61, 1), (2, 4, 16, 1), (5, 6, 7, 1),
               (2, 11, 0), (2, 4, 0)]  # the last two end in a space, not CR LF
GOOD = {2: (12.34, -5.6, 7.8), 4: (10.0, -20.0, 30.0), 5: (1.0, 0.0, 0.0), 6: (0.0, 1.0, 0.0), 7: (0.0, 0.0, 1.0),
        11: (1.0, 0.0, 0.0, 0.0), 16: (1.0,)}


def values(**changes) -> dict:
    out = dict(GOOD)
    for key, v in changes.items():
        out[int(key[1:])] = v
    return out


def parse_all(data: bytes, items, binary: bool, readback_kinds=None) -> tuple[list, StreamParser]:
    parser = StreamParser(binary, {s: items for s in range(1, 5)}, readback_kinds=readback_kinds)
    return parser.feed(data) + parser.flush_idle(), parser


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
@pytest.mark.parametrize("items, bad", [
    ((2, 4, 1), dict(v4=(811.56, 0.0, 0.0))),        # azimuth beyond 180
    ((2, 4, 1), dict(v4=(0.0, 0.0, 999.99))),        # roll beyond 180
    ((2, 4, 1), dict(v4=(0.0, 90.5, 0.0))),          # elevation beyond 90
    ((2, 4, 1), dict(v2=(9999.99, 0.0, 0.0))),       # position beyond any FASTRAK's range
    ((52, 54, 1), dict(v4=(1.5e22, 0.0, 0.0))),      # extended precision: huge angle
    ((52, 54, 1), dict(v2=(0.0, -6.6e41, 0.0))),     # extended precision: huge position
    ((2, 5, 1), dict(v5=(3.0, 0.0, 0.0))),           # a direction cosine beyond 1
])
def test_out_of_range_values_are_damage_in_every_format(items, bad, binary):
    layout = Layout(items, binary)
    good = layout.encode(1, " ", GOOD)
    if binary:  # float32 has no 6.6e41: the nearest thing a damaged binary record can hold is infinity
        bad = {k: tuple(v if abs(v) < 3e38 else float("inf") * v for v in vs) for k, vs in bad.items()}
    out, parser = parse_all(good + layout.encode(2, " ", values(**bad)) + good, items, binary)
    assert [r.station for r in out] == [1, 1]  # the bad record is dropped, its neighbours kept
    assert parser.counts.damaged >= 1


@pytest.mark.parametrize("items", ASCII_LISTS, ids=str)
@pytest.mark.parametrize("prefix", [b"2 E*ERROR*O1,2,99*ERROR* EC -3", b"2 E*ERROR*", b"2 T", b"21O 2 4", b"2 y"])
@pytest.mark.parametrize("kinds", [None, "E"], ids=["all-readbacks", "streaming"])
def test_a_cut_short_readback_never_swallows_the_next_data_record(items, prefix, kinds):
    layout = Layout(items, False)
    rec = layout.encode(3, " ", GOOD)
    out, _ = parse_all(rec + prefix + rec + rec, items, False, kinds)
    assert [type(r).__name__ for r in out] == ["Record"] * 3
    assert all(r.values == out[0].values for r in out)


def test_an_intact_readback_between_records_is_still_a_readback():
    layout = Layout((2, 11, 1), False)
    rec = layout.encode(1, " ", GOOD)
    error = b"2 E*ERROR*O1,2,99*ERROR* EC -3*PS1  *FL1 *ST0\r\n"
    out, _ = parse_all(rec + error + rec, (2, 11, 1), False)
    assert [type(r).__name__ for r in out] == ["Record", "Readback", "Record"] and out[1].kind == "E"


@pytest.mark.parametrize("pattern", [b"0", b"2", b"02", b"01", b"2 E*ERROR*" + b"0" * 100])
def test_resync_time_is_linear_in_the_input(pattern):
    def cpu_s(n: int) -> float:
        data = (pattern * (n // len(pattern) + 1))[:n]
        parser = StreamParser(False, {s: (2, 11, 1) for s in range(1, 5)})
        t0 = time.process_time()
        parser.feed(data)
        parser.flush_idle()
        return time.process_time() - t0

    small, big = cpu_s(100_000), cpu_s(400_000)
    assert big < 2.0  # quadratic resync took 2.7 s here
    assert big < 10 * small + 0.05  # 4x the input: about 4x the time (16x if quadratic)
