"""FASTRAK record codec: layouts, ASCII/binary records, readbacks, and the real capture."""

from __future__ import annotations

import os
import struct

import pytest

from armnet.fastrak.codec import (
    Layout, Record, StreamParser, encode_readback, parse_active_stations, parse_error, parse_hemisphere,
    parse_output_list, parse_status,
)

CAPTURE_LIST = (0, 2, 0, 0, 11, 1)


def parse_all(parser: StreamParser, data: bytes, chunk: int = 4096) -> list:
    out = []
    for i in range(0, len(data), chunk):
        out += parser.feed(data[i:i + chunk])
    return out + parser.flush_idle()


# --- layouts and single records -------------------------------------------------------------------------------

@pytest.mark.parametrize("items, ascii_len, binary_len", [
    ((2, 4, 1), 47, 29), ((2, 11, 1), 54, 33), ((2, 11, 0), None, 32), ((2, 11, 16, 0), None, 34),
    ((2, 4, 16, 1), 49, 31), ((2, 11, 16, 1), 56, 35), ((52, 61, 50), 95, 32), ((0, 2, 0, 0, 11, 1), 57, None),
])
def test_record_lengths_match_the_manual_and_drivers(items, ascii_len, binary_len):
    if ascii_len is not None:
        assert Layout(items, binary=False).length == ascii_len
    if binary_len is not None:
        assert Layout(items, binary=True).length == binary_len


def test_real_record_text_parses_fixed_width_with_fields_run_together():
    line = b"01   -24.74  14.23  16.78   0.5225-0.7601-0.2656 0.2805\r\n"
    rec = Layout(CAPTURE_LIST, binary=False).decode(line)
    assert (rec.station, rec.status, rec.values) == (1, " ", {2: (-24.74, 14.23, 16.78),
                                                             11: (0.5225, -0.7601, -0.2656, 0.2805)})


def test_default_record_bytes():
    layout = Layout((2, 4, 1), binary=False)
    values = {2: (12.34, -5.67, 8.90), 4: (45.0, -10.0, 179.99)}
    assert layout.encode(1, " ", values) == b"01   12.34  -5.67   8.90  45.00 -10.00 179.99\r\n"


def test_vrpn_binary_record_bytes_from_the_notes():
    expected = bytes.fromhex("303120a4704541a470b5c066660e410000803f000000000000000000000000" "20")
    layout = Layout((2, 11, 0), binary=True)
    rec = layout.decode(expected)
    assert rec.station == 1 and rec.status == " "
    assert rec.values[11] == (1.0, 0.0, 0.0, 0.0)
    assert rec.values[2] == pytest.approx((12.34, -5.67, 8.9), abs=1e-5)
    assert layout.encode(1, " ", rec.values) == expected


ALL_ITEMS = (2, 4, 5, 6, 7, 11, 16, 52, 54, 55, 56, 57, 61, 66)


@pytest.mark.parametrize("binary", [False, True])
@pytest.mark.parametrize("items", [(2, 4, 5, 6, 7, 11, 16, 1), (52, 54, 55, 56, 57, 61, 66, 0, 51), (2, 4, 50)])
def test_round_trip_of_every_item(items, binary):
    layout = Layout(items, binary)
    values = {2: (-12.5, 33.25, 0.75), 4: (-179.5, 89.5, 12.0), 5: (0.5, -0.5, 0.7071), 6: (-1.0, 0.0, 0.25),
              7: (0.125, 0.5, -0.875), 11: (0.5, -0.5, 0.5, -0.5), 16: (1.0,)}
    wanted = {Layout.code_of(i) for i in items} - {None}
    values = {c: v for c, v in values.items() if c in wanted}
    data = layout.encode(3, "x", values)
    assert len(data) == layout.length
    rec = layout.decode(data)
    assert rec.station == 3 and rec.status == "x"
    assert rec.values.keys() == values.keys()
    for code, v in values.items():
        assert rec.values[code] == pytest.approx(v, abs=1e-4)


def test_extended_precision_ascii_field_text():
    data = Layout((52, 0), binary=False).encode(2, " ", {2: (12.3457, -0.5, 100.0)})
    assert data == b"02  1.23457E+01 -5.00000E-01  1.00000E+02  "
    assert Layout((52, 0), binary=False).decode(data).values[2] == (12.3457, -0.5, 100.0)


@pytest.mark.parametrize("bad", [
    b"01   -15.37  11.08  13.3   0.6348 0.5067 0.3226 0.4860\r\n",   # a digit lost (short field)
    b"01   -15.37  11.08  13.33   0.6348 0.5067 0.3226 0.4866\r\r",  # wrong terminator
    b"01   -15.37  11.08  13.33   0.6348 0.5067 0.3226 0.4866 0",    # no terminator
    b"01   -15.37  11.0.8 13.33   0.6348 0.5067 0.3226 0.4866\r\n",   # malformed number
    b"05   -15.37  11.08  13.33   0.6348 0.5067 0.3226 0.4866\r\n",   # no such station
    b"01   -15.37  11.08  13.33   0.9348 0.9067 0.3226 0.4866\r\n",   # not a unit quaternion
    b"01  -15.37  11.08  13.33   0.6348 0.5067 0.3226 0.4866\r\n ",   # field widths shifted
])
def test_damaged_ascii_records_are_rejected(bad):
    assert Layout(CAPTURE_LIST, binary=False).decode(bad) is None


def test_damaged_binary_records_are_rejected():
    layout = Layout((2, 4, 1), binary=True)
    good = layout.encode(1, " ", {2: (1.0, 2.0, 3.0), 4: (10.0, 20.0, 30.0)})
    assert layout.decode(good) is not None
    nan = good[:3] + struct.pack("<f", float("nan")) + good[7:]
    elevation = good[:19] + struct.pack("<f", 95.0) + good[23:]
    assert layout.decode(nan) is None
    assert layout.decode(elevation) is None
    assert layout.decode(good[:-1] + b"\r") is None
    assert layout.decode(good[:2] + b"\x07" + good[3:]) is None  # status byte must be blank or a letter


def test_duplicate_quantities_and_unknown_items_are_refused():
    with pytest.raises(ValueError):
        Layout((2, 52), binary=False)
    with pytest.raises(ValueError):
        Layout((2, 8), binary=False)


# --- readbacks ---------------------------------------------------------------------------------------------------

def test_real_unit_readbacks_parse():
    # lines from a real FASTRAK 1.1.7 (protocol notes 2.2), padded back to their documented lengths
    s_line = b"21S3F2    F33  1.1.7 " + b" Polhemus Fastrak 3".ljust(32) + b"\r\n"
    assert len(s_line) == 55
    p = StreamParser()
    out = p.feed(s_line + b"21l1100\r\n" + b"2 y0\r\n" + b"2 v  0.200  0.200  0.800  0.950\r\n"
                 + b"2 X" + b" Polhemus Fastrak 3".ljust(32) + b"\r\n" + b"21O 2 4 1\r\n"
                 + b"21H  1.000  0.000  0.000\r\n")
    kinds = [r.kind for r in out]
    assert kinds == ["S", "l", "y", "v", "X", "O", "H"]
    status = parse_status(out[0])
    assert status.centimetres and not status.binary and not status.continuous
    assert status.version == "1.1.7" and status.system_id == "Polhemus Fastrak 3" and status.station_map == 3
    assert parse_active_stations(out[1]) == [1, 2]
    assert (out[2].kind, out[2].station, out[2].text) == ("y", None, "0")
    assert parse_output_list(out[5]) == (2, 4, 1)
    assert parse_hemisphere(out[6]) == (1.0, 0.0, 0.0)


def test_error_record_parses():
    rb = StreamParser().feed(b"2 E*ERROR*O:,40,2,4,1*ERROR* EC -1*PS1  *FL1 *ST0\r\n")[0]
    err = parse_error(rb)
    assert err.code == -1 and err.command == "O:,40,2,4,1"


def test_readback_encoding_matches_real_lines():
    assert encode_readback("l", 1, "1100") == b"21l1100\r\n"
    assert encode_readback("y", None, "0") == b"2 y0\r\n"


# --- stream parsing --------------------------------------------------------------------------------------------

def test_stream_parser_resyncs_after_garbage_and_truncation():
    layout = Layout((2, 11, 1), binary=True)
    recs = [Record(s, " ", {2: (float(i), -1.0, 2.5), 11: (1.0, 0.0, 0.0, 0.0)}) for i, s in
            enumerate([1, 2, 1, 2])]
    raw = [layout.encode(r.station, r.status, r.values) for r in recs]
    stream = b"\x00\xff0" + raw[0] + b"01 garbage 02\r\n" + raw[1][:20] + raw[2] + raw[3]
    p = StreamParser(binary=True, layouts={1: (2, 11, 1), 2: (2, 11, 1)})
    out = parse_all(p, stream, chunk=7)
    assert [(r.station, r.values[2][0]) for r in out] == [(1, 0.0), (1, 2.0), (2, 3.0)]
    assert p.counts.skipped_bytes > 0


def test_records_without_crlf_wait_for_the_next_intact_record_or_idle():
    layout = Layout((2, 11, 0), binary=True)  # VRPN's list: a lone trailing space is weak framing evidence
    rec = layout.encode(1, " ", {2: (1.0, 2.0, 3.0), 11: (1.0, 0.0, 0.0, 0.0)})
    p = StreamParser(binary=True, layouts={1: (2, 11, 0)})
    assert p.feed(rec) == []                 # framing not yet confirmed
    assert p.feed(rec[:3]) == []             # a header alone is not enough
    assert len(p.feed(rec[3:])) == 1         # the next intact record confirms the first
    assert len(p.flush_idle()) == 1          # and the line going quiet confirms the last
    p2 = StreamParser(binary=True, layouts={1: (2, 11, 0)})
    assert p2.feed(rec + b"\x99garbage" + rec) == [] and len(p2.flush_idle()) == 1  # one followed by garbage is dropped


# --- the real capture --------------------------------------------------------------------------------------------

def _reference_record(text: bytes) -> Record | None:
    """Independent check of one 55-character capture line: slice the fixed-width fields and test each char."""
    if len(text) != 55 or text[:1] != b"0" or text[1:2] not in (b"1", b"2", b"3", b"4") or text[3:4] != b" ":
        return None
    if text[2:3] != b" " and not text[2:3].isalpha():
        return None
    if text[25:27] != b"  ":
        return None
    fields = [(text[4 + 7 * k:11 + 7 * k], 2) for k in range(3)] + [(text[27 + 7 * k:34 + 7 * k], 4) for k in range(4)]
    nums = []
    for f, decimals in fields:
        s = f.decode("latin-1")
        body = s.lstrip(" ")
        intpart, dot, frac = body.partition(".")
        digits = intpart[1:] if intpart.startswith("-") else intpart
        if not (dot and len(frac) == decimals and frac.isdigit() and digits.isdigit()):
            return None
        nums.append(float(s))
    q = nums[3:]
    if abs(sum(x * x for x in q) - 1.0) > 0.01:
        return None
    return Record(int(text[1:2]), text[2:3].decode(), {2: tuple(nums[:3]), 11: tuple(q)})


def _capture_path() -> str:
    path = os.environ.get("ARMNET_FASTRAK_CAPTURE")
    if not path or not os.path.exists(path):
        pytest.skip("ARMNET_FASTRAK_CAPTURE not set (path of the real FASTRAK ASCII capture)")
    return path


def test_real_capture_intact_records_parse_and_damaged_ones_are_rejected():
    data = open(_capture_path(), "rb").read()
    lines = data.split(b"\r\n")[:-1]  # every record ends in CR LF; the final piece is empty
    expected, damaged = [], 0
    for line in lines:
        ref = _reference_record(line)
        if ref is None:
            damaged += 1
            ref = _reference_record(line[-55:])  # an intact record right after a host read overrun
        if ref is not None:
            expected.append(ref)
    parser = StreamParser(layouts={s: CAPTURE_LIST for s in range(1, 5)})
    got = parse_all(parser, data, chunk=1000)
    assert all(isinstance(r, Record) for r in got)
    assert [(r.station, r.status, r.values) for r in got] == [(r.station, r.status, r.values) for r in expected]
    assert len(got) > 99_900 and 10 <= damaged <= 40
    assert {r.station for r in got[:156]} == {2} and got[156].station == 1
    assert parser.counts.damaged + parser.counts.skipped_bytes > 0


def test_real_capture_in_odd_chunks_gives_the_same_records():
    data = open(_capture_path(), "rb").read()[:200_000]
    whole = parse_all(StreamParser(layouts={s: CAPTURE_LIST for s in range(1, 5)}), data, chunk=len(data))
    bits = parse_all(StreamParser(layouts={s: CAPTURE_LIST for s in range(1, 5)}), data, chunk=13)
    assert [(r.station, r.values) for r in whole] == [(r.station, r.values) for r in bits]
    assert len(whole) > 3000


def test_records_are_stamped_with_the_arrival_of_their_last_byte():
    layout = Layout((2, 11, 0), binary=True)
    a = layout.encode(1, " ", {2: (1.0, 2.0, 3.0), 11: (1.0, 0.0, 0.0, 0.0)})
    b = layout.encode(2, " ", {2: (4.0, 5.0, 6.0), 11: (0.0, 1.0, 0.0, 0.0)})
    p = StreamParser(binary=True, layouts={1: (2, 11, 0), 2: (2, 11, 0)})
    assert p.feed(a[:10], 100.0) == [] and p.feed(a[10:], 101.0) == []  # a waits for confirmation...
    first = p.feed(b, 105.0)
    assert [(r.station, r.arrival_s) for r in first] == [(1, 101.0)]   # ...but keeps its own arrival time
    assert [(r.station, r.arrival_s) for r in p.flush_idle()] == [(2, 105.0)]
