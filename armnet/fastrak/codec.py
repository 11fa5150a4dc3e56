"""FASTRAK record codec: output-list layouts, data records (ASCII and binary), readback records, a resyncing
stream parser.

Byte layouts follow the FASTRAK manual (OPM00PI002-G) as summarised in the project's protocol notes: a data record
is ``'0'``, station ``'1'..'4'``, a status byte (space, or a BIT error letter), then the station's output-list items
in order. ASCII numbers are fixed width with no separator before a minus sign (``%7.2f``, ``%7.4f``, extended
``%12.5E`` + blank); binary numbers are IEEE float32 little-endian; items 0/50 (space) and 1/51 (CR LF) are literal.
Readback records start with ``'2'``, a station digit or blank, a letter, and end with CR LF; they stay ASCII in binary
mode. Values stay in device units (inches or cm, degrees); :mod:`armnet.fastrak.sensor_poses` converts them.
"""

from __future__ import annotations

import collections
import functools
import re
import struct
from dataclasses import dataclass, field
from typing import Iterable, Sequence

# --- output-list items --------------------------------------------------------------------------------------------

SPACE_ITEMS = (0, 50)
CRLF_ITEMS = (1, 51)
#: item code -> (ASCII code it is reported under, number of values, ASCII field kind)
_VALUE_ITEMS: dict[int, tuple[int, int, str]] = {
    2: (2, 3, "f2"), 3: (3, 3, "f2"), 4: (4, 3, "f2"),
    5: (5, 3, "f4"), 6: (6, 3, "f4"), 7: (7, 3, "f4"), 11: (11, 4, "f4"),
    52: (2, 3, "e"), 53: (3, 3, "e"), 54: (4, 3, "e"),
    55: (5, 3, "e"), 56: (6, 3, "e"), 57: (7, 3, "e"), 61: (11, 4, "e"),
}
STYLUS_ITEMS = (16, 66)
SUPPORTED_ITEMS = frozenset((*SPACE_ITEMS, *CRLF_ITEMS, *_VALUE_ITEMS, *STYLUS_ITEMS))
DEFAULT_OUTPUT_LIST = (2, 4, 1)

_ASCII_WIDTH = {"f2": 7, "f4": 7, "e": 13}
_ASCII_FMT = {"f2": "%7.2f", "f4": "%7.4f", "e": "%12.5E "}
# fixed-width number fields: the lookahead pins the width, the group pins the form printf gives (blanks, optional
# minus, digits without a leading zero)
_ASCII_RE = {
    "f2": r"(?=[ \-\d]{4}\.\d\d)( *-?(?:0|[1-9]\d*)\.\d\d)",
    "f4": r"(?=[ \-\d]{2}\.\d{4})( *-?(?:0|[1-9]\d*)\.\d{4})",
    "e": r"([ \-]\d\.\d{5}E[+\-]\d\d) ",
}
#: plausibility bounds per ASCII code (device units), every format (ASCII, extended, binary): a record outside them
#: is damaged, not data. Positions: the FASTRAK works out to 120 in / 305 cm (manual p.12), with room for an
#: alignment offset; angles: azimuth and roll within +-180, elevation +-90 (manual p.64); direction cosines and
#: quaternion components within +-1 (the quaternion also of unit norm).
_BOUNDS = {2: 400.0, 3: 400.0, 4: 180.01, 5: 1.001, 6: 1.001, 7: 1.001, 11: 1.001}
_ELEVATION_MAX = 90.01
_QUATERNION_NORM_TOL = 0.01
HEADER_LEN = 3
STATUS_OK = " "


@dataclass(frozen=True, slots=True)
class Record:
    """One data record: station 1..4, status byte (``' '`` ok or the BIT letter), values by ASCII item code
    (binary/extended items are reported under their ASCII code: 52 -> 2, 61 -> 11, 66 -> 16), device units."""

    station: int
    status: str
    values: dict[int, tuple[float, ...]]
    arrival_s: float = float("nan")  # host time.time() when the record's last byte arrived


@dataclass(frozen=True, slots=True)
class Readback:
    """A ``'2'`` record: ``kind`` is its letter (``S``, ``l``, ``O``, ``H``, ``E``...), ``station`` 1..4 or None
    for a blank, ``text`` the bytes after the letter up to (not including) CR LF."""

    kind: str
    station: int | None
    text: str
    arrival_s: float = float("nan")


@functools.lru_cache(maxsize=256)
def cached_layout(items: tuple[int, ...], binary: bool) -> "Layout":
    """A shared Layout per (output list, format): building one generates its decoder."""
    return Layout(tuple(items), binary)


def _is_status_byte(b: int) -> bool:
    return b == 0x20 or 0x41 <= b <= 0x5A or 0x61 <= b <= 0x7A


@dataclass(frozen=True)
class Layout:
    """The byte layout of one station's data record for an output list, in ASCII or binary."""

    items: tuple[int, ...]
    binary: bool
    length: int = field(init=False)
    terminated: bool = field(init=False)  # the record ends with CR LF: strong framing evidence on its own

    def __post_init__(self) -> None:
        items = tuple(int(i) for i in self.items)
        object.__setattr__(self, "items", items)
        unknown = [i for i in items if i not in SUPPORTED_ITEMS]
        if unknown:
            raise ValueError(f"unsupported FASTRAK output-list item(s) {unknown}")
        codes = [self.code_of(i) for i in items if self.code_of(i) is not None]
        if len(codes) != len(set(codes)):
            raise ValueError(f"output list {items} names the same quantity twice")
        if len(items) > 32:
            raise ValueError("an output list holds at most 32 items")
        n = HEADER_LEN + sum(self._item_len(i) for i in items)
        object.__setattr__(self, "length", n)
        object.__setattr__(self, "terminated", bool(items) and items[-1] in CRLF_ITEMS)
        object.__setattr__(self, "_struct", self._build_struct() if self.binary else None)
        object.__setattr__(self, "_regex", None if self.binary else self._build_regex())
        self._build_decoder()

    @staticmethod
    def code_of(item: int) -> int | None:
        if item in _VALUE_ITEMS:
            return _VALUE_ITEMS[item][0]
        if item in STYLUS_ITEMS:
            return 16
        return None

    def _item_len(self, item: int) -> int:
        if item in SPACE_ITEMS:
            return 1
        if item in CRLF_ITEMS or item in STYLUS_ITEMS:
            return 2
        _, n, kind = _VALUE_ITEMS[item]
        return 4 * n if self.binary else _ASCII_WIDTH[kind] * n

    def _build_struct(self) -> struct.Struct:
        parts = ["<3s"]
        for i in self.items:
            if i in SPACE_ITEMS:
                parts.append("1s")
            elif i in CRLF_ITEMS or i in STYLUS_ITEMS:
                parts.append("2s")
            else:
                parts.append(f"{_VALUE_ITEMS[i][1]}f")
        return struct.Struct("".join(parts))

    def _build_regex(self) -> re.Pattern:
        parts = [r"0([1-4])([ A-Za-z])"]
        for i in self.items:
            if i in SPACE_ITEMS:
                parts.append(" ")
            elif i in CRLF_ITEMS:
                parts.append(r"\r\n")
            elif i in STYLUS_ITEMS:
                parts.append(r" ([01])")
            else:
                _, n, kind = _VALUE_ITEMS[i]
                parts.append(_ASCII_RE[kind] * n)
        return re.compile("".join(parts).encode(), re.DOTALL)

    # -- encode ----------------------------------------------------------------------------------------------------
    def encode(self, station: int, status: str, values: dict[int, Sequence[float]]) -> bytes:
        """Bytes of one record; ``values`` is keyed by ASCII item code in device units."""
        out = [b"0", str(station).encode(), status.encode()]
        for i in self.items:
            if i in SPACE_ITEMS:
                out.append(b" ")
            elif i in CRLF_ITEMS:
                out.append(b"\r\n")
            elif i in STYLUS_ITEMS:
                out.append(b" 1" if values.get(16, (0,))[0] else b" 0")
            else:
                code, n, kind = _VALUE_ITEMS[i]
                v = values[code]
                if len(v) != n:
                    raise ValueError(f"item {i} needs {n} values, got {len(v)}")
                if self.binary:
                    out.append(struct.pack(f"<{n}f", *v))
                else:
                    out.append("".join(_ASCII_FMT[kind] % x for x in v).encode())
        return b"".join(out)

    # -- decode ----------------------------------------------------------------------------------------------------
    def decode(self, buf: bytes | bytearray, start: int = 0, arrival_s: float = float("nan")) -> Record | None:
        """The record at ``buf[start:start+length]``, or None if those bytes are not an intact record."""
        end = start + self.length
        if end > len(buf) or buf[start] != 0x30 or not 0x31 <= buf[start + 1] <= 0x34:
            return None
        return self._decoder(buf, start, end, arrival_s)

    def _build_decoder(self) -> None:
        """Generate this layout's decoder as straight-line code (several times faster than a generic loop).

        ASCII: the layout's regex pins every field's width and form; then each field is one ``float``.
        Binary: ``struct`` unpacks the record; literal space / CR LF items and the stylus bytes are checked.
        Both then apply the plausibility checks that reject damaged records (see ``_checks_code``)."""
        lines = ["def decode(buf, start, end, arrival_s):"]
        values = []
        if self.binary:
            lines += ["    if not _is_status_byte(buf[start + 2]):", "        return None",
                      "    f = unpack_from(buf, start)"]
            k = 1
            for i in self.items:
                if i in SPACE_ITEMS or i in CRLF_ITEMS:
                    lit = b" " if i in SPACE_ITEMS else b"\r\n"
                    lines += [f"    if f[{k}] != {lit!r}:", "        return None"]
                    k += 1
                elif i in STYLUS_ITEMS:
                    lines += [f"    if f[{k}] != b' 0' and f[{k}] != b' 1':", "        return None"]
                    values.append((16, f"(float(f[{k}][1] - 48),)"))
                    k += 1
                else:
                    code, n, _ = _VALUE_ITEMS[i]
                    values.append((code, f"f[{k}:{k + n}]"))
                    k += n
            station, status = "buf[start + 1] - 48", "chr(buf[start + 2])"
        else:
            lines += ["    m = fullmatch(buf, start, end)", "    if m is None:", "        return None",
                      "    g = m.groups()"]
            k = 2
            for i in self.items:
                if i in STYLUS_ITEMS:
                    values.append((16, f"(float(g[{k}]),)"))
                    k += 1
                elif i in _VALUE_ITEMS:
                    code, n, _ = _VALUE_ITEMS[i]
                    values.append((code, "(" + ", ".join(f"float(g[{k + j}])" for j in range(n)) + ",)"))
                    k += n
            station, status = "g[0][0] - 48", "chr(g[1][0])"
        for code, expr in values:
            lines.append(f"    v{code} = {expr}")
        lines += self._checks_code([code for code, _ in values])
        items = ", ".join(f"{code}: v{code}" for code, _ in values)
        lines.append(f"    return Record({station}, {status}, {{{items}}}, arrival_s)")
        env = {"Record": Record, "_is_status_byte": _is_status_byte, "float": float, "chr": chr,
               "unpack_from": self._struct.unpack_from if self.binary else None,
               "fullmatch": None if self.binary else self._regex.fullmatch}
        exec("\n".join(lines), env)  # noqa: S102 - source built above from fixed templates only
        object.__setattr__(self, "_decoder", env["decode"])

    def _checks_code(self, codes: list[int]) -> list[str]:
        """Plausibility checks in every format: values within ``_BOUNDS`` (the comparisons are false for NaN),
        elevation within +-90 deg, quaternion of unit norm."""
        out = []
        for code in codes:
            if code in _BOUNDS:
                b = _BOUNDS[code]
                out += [f"    for x in v{code}:", f"        if not -{b} <= x <= {b}:", "            return None"]
            if code == 4:
                out += [f"    if not -{_ELEVATION_MAX} <= v4[1] <= {_ELEVATION_MAX}:", "        return None"]
            if code == 11:
                t = _QUATERNION_NORM_TOL
                out += ["    q0, q1, q2, q3 = v11",
                        f"    if not -{t} < q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3 - 1.0 < {t}:", "        return None"]
        return out


# --- readback records ---------------------------------------------------------------------------------------------

#: readback letter -> total record length in bytes including CR LF (None: variable)
READBACK_LENGTHS: dict[str, tuple[int, ...] | None] = {
    "S": (54, 55), "l": (9,), "H": (26,), "G": (26,), "I": (12,), "r": (29,), "V": (53,), "Q": (59,),
    "A": (68,), "X": (37,), "y": (6,), "v": (33,), "x": (33,), "O": None, "E": None, "N": (26,), "T": None,
}
READBACK_MAX_LEN = 160
_GLOBAL_READBACKS = frozenset("XyvxET")


def _readback_end(buf: bytes | bytearray, start: int) -> int | None:
    """End index (exclusive) of a readback record starting at ``start``; -1 if it cannot be one; None if more
    bytes are needed to decide."""
    if len(buf) - start < 3:
        return None
    st, kind = buf[start + 1], chr(buf[start + 2])
    if kind not in READBACK_LENGTHS or not (st == 0x20 or 0x31 <= st <= 0x34):
        return -1
    if (st == 0x20) != (kind in _GLOBAL_READBACKS):
        return -1
    lengths = READBACK_LENGTHS[kind]
    if lengths is not None:
        for n in lengths:
            if len(buf) - start < n:
                return None
            if buf[start + n - 2:start + n] == b"\r\n" and b"\r" not in buf[start:start + n - 2]:
                return start + n
        return -1
    end = buf.find(b"\r\n", start + 3, start + READBACK_MAX_LEN)
    if end < 0:
        return None if len(buf) - start < READBACK_MAX_LEN else -1
    return end + 2


#: what the text of each readback kind may look like: anything else is damage or garbage, not a readback
_READBACK_TEXT = {
    "S": r"[0-9A-Fa-f]{3}[ -~]*", "l": r"[01]{4}", "y": r"\d", "O": r"(?:[ \d]\d)*", "E": r"\*ERROR\*[ -~]*",
    "T": r"[ \d]{3}[ -~]*", "X": r"[ -~]*",
    **{k: r"[ \d.+\-E]*" for k in "HGIrVQANvx"},
}
_READBACK_RE = {k: re.compile(v) for k, v in _READBACK_TEXT.items()}


def _decode_readback(chunk: bytes, arrival_s: float) -> Readback | None:
    try:
        text = chunk[3:-2].decode("ascii")
    except UnicodeDecodeError:
        return None
    kind = chr(chunk[2])
    if not _READBACK_RE[kind].fullmatch(text):
        return None
    st = chunk[1]
    return Readback(kind, None if st == 0x20 else st - 0x30, text, arrival_s)


def encode_readback(kind: str, station: int | None, text: str) -> bytes:
    """Bytes of a readback record: ``'2'``, station digit or blank, letter, text, CR LF."""
    return b"2" + (b" " if station is None else str(station).encode()) + kind.encode() + text.encode("ascii") + b"\r\n"


@dataclass(frozen=True)
class SystemStatus:
    """The ``S`` record (55 bytes): flags, BIT error, version, system ID, active-station map."""

    station: int | None
    binary: bool
    centimetres: bool
    compensation: bool
    continuous: bool
    bit_error: str
    version: str
    system_id: str
    station_map: int | None

    @property
    def units(self) -> str:
        return "cm" if self.centimetres else "inches"


def parse_status(rb: Readback) -> SystemStatus:
    """Decode an ``S`` readback; raises ValueError if it is not one."""
    if rb.kind != "S" or len(rb.text) < 49:
        raise ValueError(f"not a FASTRAK status record: {rb!r}")
    t = rb.text
    try:
        flags = int(t[0:3], 16)
    except ValueError as exc:
        raise ValueError(f"bad status flags in {rb!r}") from exc
    smap = t[9:10]
    return SystemStatus(
        station=rb.station, binary=bool(flags & 1), centimetres=bool(flags & 2), compensation=bool(flags & 4),
        continuous=bool(flags & 8), bit_error=t[3:6].strip(), version=t[12:18].strip(), system_id=t[18:50].strip(),
        station_map=int(smap, 16) if smap and smap in "0123456789ABCDEFabcdef" else None)


def parse_active_stations(rb: Readback) -> list[int]:
    """Stations switched on, from an ``l`` readback (``21l1100``)."""
    if rb.kind != "l" or not re.fullmatch(r"[01]{4}", rb.text):
        raise ValueError(f"not a FASTRAK station-state record: {rb!r}")
    return [i + 1 for i, c in enumerate(rb.text) if c == "1"]


def parse_output_list(rb: Readback) -> tuple[int, ...]:
    """Item codes from an ``O`` readback (each item as I2: ``21O 2 4 1``)."""
    if rb.kind != "O" or len(rb.text) % 2:
        raise ValueError(f"not a FASTRAK output-list record: {rb!r}")
    return tuple(int(rb.text[i:i + 2]) for i in range(0, len(rb.text), 2))


def parse_hemisphere(rb: Readback) -> tuple[float, float, float]:
    """Hemisphere vector from an ``H`` readback (3 x ``%7.3f``)."""
    if rb.kind != "H" or len(rb.text) != 21:
        raise ValueError(f"not a FASTRAK hemisphere record: {rb!r}")
    return tuple(float(rb.text[i:i + 7]) for i in range(0, 21, 7))  # type: ignore[return-value]


@dataclass(frozen=True)
class CommandError:
    """A command-error record (``2 E*ERROR*...EC code...``)."""

    command: str
    code: int
    text: str


def parse_error(rb: Readback) -> CommandError:
    m = re.match(r"\*ERROR\*(.*?)\*ERROR\* EC *(-?\d+)", rb.text) if rb.kind == "E" else None
    if m is None:
        raise ValueError(f"not a FASTRAK error record: {rb!r}")
    return CommandError(m.group(1), int(m.group(2)), rb.text)


_RECORD_START = re.compile(b"[02]")  # first byte of a data record ('0') or of a readback ('2')


# --- stream parser ------------------------------------------------------------------------------------------------

@dataclass
class ParserCounts:
    records: int = 0
    readbacks: int = 0
    skipped_bytes: int = 0   # bytes that belonged to no intact record (garbage, damaged or truncated records)
    damaged: int = 0         # record-shaped candidates that failed validation


class StreamParser:
    """Incremental parser for the bytes a FASTRAK sends: feed chunks, get intact records and readbacks back.

    It never raises on input. Each station's layout comes from its output list (``set_layout``); stations
    without one are parsed with the device default ``2,4,1``. On bytes that are not an intact record it moves
    on by one byte and looks for the next header (``'0'`` + station + status byte, or ``'2'`` + readback
    header), so one damaged record costs only that record. A record whose list does not end in CR LF (item 1)
    is accepted only once an intact record (or a readback) follows it, or :meth:`flush_idle` says the line
    went quiet: a lone trailing space (VRPN's ``2,11,0``) is weak evidence, since status bytes are spaces too.
    With no terminator at all the framing is inherently ambiguous (a truncated record plus the next bytes can
    be a well-formed record), so hosts should end lists with item 1 or 0 as every known driver does;
    :class:`armnet.fastrak.client.FastrakClient` defaults to ``2,11,1``.
    """

    def __init__(self, binary: bool = False, layouts: dict[int, Sequence[int]] | None = None,
                 readback_kinds: Iterable[str] | None = None) -> None:
        self.binary = binary
        #: readback letters recognised (None: all). A host streaming data expects none but errors (``{"E"}``),
        #: so garbage that happens to look like the start of a readback cannot swallow data records.
        self.readback_kinds = None if readback_kinds is None else frozenset(readback_kinds)
        self._lists: dict[int, tuple[int, ...]] = {s: DEFAULT_OUTPUT_LIST for s in range(1, 5)}
        for s, items in (layouts or {}).items():
            self._lists[s] = tuple(items)
        self._layouts: dict[int, Layout] = {}
        self._rebuild()
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._arrivals: collections.deque[tuple[int, float]] = collections.deque()  # (chunk end offset, time)
        self.counts = ParserCounts()

    def _rebuild(self) -> None:
        self._layouts = {s: cached_layout(items, self.binary) for s, items in self._lists.items()}
        self._max_len = max(max(l.length for l in self._layouts.values()), READBACK_MAX_LEN)

    def set_binary(self, binary: bool) -> None:
        if binary != self.binary:
            self.binary = binary
            self._rebuild()

    def set_layout(self, station: int, items: Sequence[int]) -> None:
        self._lists[station] = tuple(items)
        self._rebuild()

    def layout(self, station: int) -> Layout:
        return self._layouts[station]

    def reset(self) -> None:
        """Forget buffered bytes (after a flush or reconnect)."""
        self.counts.skipped_bytes += len(self._buf)
        self._base += len(self._buf)
        self._buf.clear()
        self._arrivals.clear()

    def feed(self, data: bytes, arrival_s: float = float("nan")) -> list[Record | Readback]:
        """Parse ``data`` (which arrived at ``arrival_s``) after whatever is buffered; returns the intact records
        completed so far, in order, each stamped with the arrival time of the chunk that held its last byte."""
        self._buf += data
        self._arrivals.append((self._base + len(self._buf), arrival_s))
        return self._scan(idle=False)

    def flush_idle(self) -> list[Record | Readback]:
        """The line has been quiet: accept a buffered record not ending in CR LF that is complete and intact."""
        return self._scan(idle=True)

    def _arrival(self, end: int) -> float:
        """Arrival time of the chunk holding buffer byte ``end - 1``."""
        arrivals, at = self._arrivals, self._base + end
        while len(arrivals) > 1 and arrivals[0][0] < at:
            arrivals.popleft()
        return arrivals[0][1] if arrivals else float("nan")

    def _scan(self, idle: bool) -> list[Record | Readback]:
        buf = self._buf
        out: list[Record | Readback] = []
        pos, n = 0, len(buf)
        while pos < n:
            b = buf[pos]
            if b == 0x30:
                st = buf[pos + 1] - 0x30 if pos + 1 < n else None
                if st is None:
                    break
                layout = self._layouts.get(st)
                if layout is None:
                    pos = self._skip(pos)
                    continue
                end = pos + layout.length
                if end > n:
                    break  # wait for the rest
                arrivals = self._arrivals  # the chunk holding the record's last byte (usually the only one)
                t = arrivals[0][1] if len(arrivals) == 1 else self._arrival(end)
                rec = layout._decoder(buf, pos, end, t)  # header already checked: '0' and a known station
                if rec is not None and not layout.terminated:
                    confirmed = self._confirmed_by_next(end)
                    if confirmed is None and not idle:
                        break  # wait for the next record to confirm the framing
                    if confirmed is False:
                        rec = None
                if rec is None:
                    self.counts.damaged += 1
                    pos = self._skip(pos)
                    continue
                out.append(rec)
                self.counts.records += 1
                pos = end
            elif b == 0x32:
                kinds = self.readback_kinds
                if kinds is not None and (pos + 2 >= n or chr(buf[pos + 2]) not in kinds):
                    if pos + 2 >= n:
                        break
                    pos = self._skip(pos)
                    continue
                end = _readback_end(buf, pos)
                if end is None:  # waiting for its CR LF, unless a data record already came after a cut-short one
                    inner = self._holds_data_record(pos + 3, n)
                    if inner is None:
                        break
                    self.counts.damaged += 1
                    self.counts.skipped_bytes += inner - pos
                    pos = inner
                    continue
                rb = _decode_readback(bytes(buf[pos:end]), self._arrival(end)) if end > 0 else None
                inner = self._holds_data_record(pos + 3, end) if rb is not None else None
                if inner is not None:  # a cut-short readback (no CR LF of its own) followed by data
                    self.counts.damaged += 1
                    self.counts.skipped_bytes += inner - pos
                    pos = inner
                    continue
                if rb is None:
                    pos = self._skip(pos)
                    continue
                out.append(rb)
                self.counts.readbacks += 1
                pos = end
            else:
                pos = self._skip(pos)
        del buf[:pos]
        self._base += pos
        if len(buf) > 4 * self._max_len:  # cannot happen with sane layouts; bound memory on pathological input
            cut = len(buf) - self._max_len
            self.counts.skipped_bytes += cut
            del buf[:cut]
            self._base += cut
        return out

    def _confirmed_by_next(self, pos: int) -> bool | None:
        """Does an intact record (or a readback header) start at ``pos``? None: not enough bytes yet."""
        buf = self._buf
        if len(buf) - pos < HEADER_LEN:
            return None
        if buf[pos] == 0x32:
            return chr(buf[pos + 2]) in READBACK_LENGTHS and (buf[pos + 1] == 0x20 or 0x31 <= buf[pos + 1] <= 0x34)
        layout = self._layouts.get(buf[pos + 1] - 0x30) if buf[pos] == 0x30 else None
        if layout is None:
            return False
        if len(buf) - pos < layout.length:
            return None
        return layout.decode(buf, pos) is not None

    def _skip(self, pos: int) -> int:
        """Index of the next possible record start after ``pos``; counts the bytes passed over. One search for
        either marker, so resyncing costs time linear in the bytes passed over (not in the buffer's size)."""
        buf = self._buf
        m = _RECORD_START.search(buf, pos + 1)
        nxt = m.start() if m is not None else len(buf)
        self.counts.skipped_bytes += nxt - pos
        return nxt

    def _holds_data_record(self, start: int, end: int) -> int | None:
        """Index of the first intact data record inside ``buf[start:end]`` (a readback candidate), or None: a
        cut-short readback must not swallow the data record that follows it."""
        buf = self._buf
        p = buf.find(b"0", start, end)
        while p >= 0:
            layout = self._layouts.get(buf[p + 1] - 0x30) if p + 1 < len(buf) else None
            if layout is not None and p + layout.length <= len(buf) and layout.decode(buf, p) is not None:
                return p
            p = buf.find(b"0", p + 1, end)
        return None
