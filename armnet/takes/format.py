"""The take format (schema ``armnet-take``, documented in ``docs/takes.md``): file names, the row layout
(``RECORD_DTYPE``), item codes, units, the labels, the checksums and the checks both the writer and the reader
apply.

A take is a directory ``NAME.take/``:

- ``header.json`` — written once, atomically, before any sample: schema, labels, device settings (units, output
  lists), the station -> body-part map, the calibration and the numpy dtype of the rows.
- ``records.bin`` — a 16-byte file header (``RECORDS_MAGIC``, version, row size) and then fixed-size little-endian
  rows (``RECORD_DTYPE``), one per tracker record, appended and flushed (flush + fsync) at least every
  ``flush_interval_s``. Each row carries a sync word, a sequence number and a CRC32 of its other bytes.
- ``end.json`` — written atomically by ``close()``: the row count. Its absence means the writer never closed
  (crash, kill); the take still opens with everything up to the last flush.

Raw samples are stored in device units (positions in the header's ``units``, angles in degrees); features and
metres are derived at read time, so a new arm specification can be applied to old takes.

Integrity (schema version 3): ``header.json`` and ``end.json`` carry a ``checksum`` (SHA-256 of their canonical
JSON without it) and every ``events.jsonl`` line a sequence number ``_seq`` and a ``_check`` digest; the header's
fields are checked for type and range. Anything that does not match is a ``TakeError`` naming the file and field.
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from armnet.names import name_problem
from armnet.row_crc import crc32_rows

SCHEMA = "armnet-take"
SCHEMA_VERSION = 3  # 2: the stage anchor is a header field (version 1 kept it in extra["stage_anchor"]);
#                     3: checksums in header.json / end.json, sequence and digest on every events.jsonl line
CHECKSUMS_SINCE = 3
RECORDS_VERSION = 1
CHECKSUM_KEY = "checksum"
EVENT_SEQ, EVENT_CHECK = "_seq", "_check"  # reserved keys of an events.jsonl line
HEADER_FILE = "header.json"
RECORDS_FILE = "records.bin"
END_FILE = "end.json"
EVENTS_FILE = "events.jsonl"  # task events (vanish, grasp, touch, release), one JSON object per line
TAKE_SUFFIX = ".take"

RECORDS_MAGIC = b"ARMNETRB"  # records.bin file header: magic, u4 version, u4 row size
RECORDS_FILE_HEADER = struct.Struct("<8sII")
ROW_SYNC = 0xA55A  # first two bytes of every row
MAX_TORN_ROWS = 2048  # more bad rows at the end than a crash can leave (unflushed buffer + ~1 s) is corruption

# field presence bits in a row's ``fields``
HAS_POS, HAS_EULER, HAS_QUAT, HAS_STYLUS, HAS_DEVICE_TIME = 1, 2, 4, 8, 16

RECORD_DTYPE = np.dtype(
    [
        ("sync", "<u2"),  # ROW_SYNC
        ("station", "u1"),  # 1..4
        ("status", "u1"),  # ASCII code of the record's status character
        ("fields", "u1"),  # HAS_* bits: which of the value columns were in the record
        ("reserved", "u1"),  # 0
        ("seq", "<u4"),  # row index in the file, from 0
        ("arrival_s", "<f8"),  # host clock when the record was complete, seconds (time.time() epoch or relative)
        ("device_s", "<f8"),  # device timestamp, seconds; NaN when the device sends none (FASTRAK)
        ("pos", "<f8", (3,)),  # item 2/52: x, y, z in header units (cm or in); NaN if absent
        ("euler_deg", "<f8", (3,)),  # item 4/54: azimuth, elevation, roll, degrees; NaN if absent
        ("quat", "<f8", (4,)),  # item 11/61: q0 (scalar), q1, q2, q3; NaN if absent
        ("stylus", "<i2"),  # item 16/66: 0/1; -1 if absent
        ("crc32", "<u4"),  # zlib.crc32 of all the row's preceding bytes
    ]
)
assert RECORD_DTYPE.itemsize == 112

# output-list item code -> (row column, presence bit). Items 0 (space) and 1 (CRLF) are formatting only.
ITEM_COLUMNS: dict[int, tuple[str, int]] = {
    2: ("pos", HAS_POS),
    52: ("pos", HAS_POS),
    4: ("euler_deg", HAS_EULER),
    54: ("euler_deg", HAS_EULER),
    11: ("quat", HAS_QUAT),
    61: ("quat", HAS_QUAT),
    16: ("stylus", HAS_STYLUS),
    66: ("stylus", HAS_STYLUS),
}
FORMAT_ITEMS = (0, 1, 50, 51)
ASCII_CODE = {52: 2, 54: 4, 61: 11, 66: 16}
DEFAULT_CODES = (2, 4, 11, 16)
UNITS_TO_M = {"cm": 0.01, "in": 0.0254, "m": 1.0}
UNIT_ALIASES = {"inches": "in", "inch": "in", "centimetres": "cm", "centimeters": "cm", "metres": "m", "meters": "m"}
DEVICE_UNITS = {"in": "inches", "cm": "cm"}  # take units -> armnet.fastrak.sensor_poses units


def take_units(units: str) -> str:
    """The take spelling (``cm``, ``in``, ``m``) of a length unit; accepts the FASTRAK driver's ``inches``."""
    u = UNIT_ALIASES.get(units, units)
    if u not in UNITS_TO_M:
        raise TakeError(f"units {units!r}: expected one of {sorted(UNITS_TO_M)} (or 'inches')")
    return u


class TakeError(ValueError):
    """A take that cannot be read or written as asked; the message names the file and the problem."""


@dataclass
class TakeLabels:
    """What a take is: thesis naming ``<user>-<task>-<run>`` (e.g. ``B-rot-3``), plus session and free notes."""

    user: str
    task: str
    run: int
    session: int = 1
    notes: str = ""

    def __post_init__(self) -> None:
        for what, value in (("user", self.user), ("task", self.task)):
            problem = name_problem(value) if isinstance(value, str) else "not text"
            if problem is None and (" " in value or "\t" in value or (what == "task" and "-" in value)):
                problem = "has a space" if " " in value or "\t" in value else "has a '-'"
            if problem is not None:
                raise TakeError(f"take labels: {what} {value!r}: {problem} (user and task are non-empty names "
                                f"without spaces, slashes or control characters, and the task without '-')")
        for what, value in (("run", self.run), ("session", self.session)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < 10**9:
                raise TakeError(f"take labels: {what} must be a whole number >= 0, got {value!r}")
        if not isinstance(self.notes, str):
            raise TakeError(f"take labels: notes must be text, got {self.notes!r}")

    @property
    def name(self) -> str:
        return f"{self.user}-{self.task}-{self.run}"

    @classmethod
    def from_name(cls, name: str, session: int = 1, notes: str = "") -> "TakeLabels":
        """Parse ``B-rot-3`` (a ``.take`` suffix is ignored)."""
        stem = name[: -len(TAKE_SUFFIX)] if name.endswith(TAKE_SUFFIX) else name
        parts = stem.rsplit("-", 2)
        if len(parts) != 3 or not parts[0] or not parts[1] or not parts[2].isdigit():
            raise TakeError(f"take name {name!r} is not <user>-<task>-<run>, e.g. B-rot-3")
        return cls(parts[0], parts[1], int(parts[2]), session, notes)

    def to_dict(self) -> dict:
        return {"user": self.user, "task": self.task, "run": self.run, "session": self.session, "notes": self.notes}

    @classmethod
    def from_dict(cls, d: Mapping) -> "TakeLabels":
        """Strict: ``user``/``task`` text, ``run``/``session`` whole numbers, ``notes`` text; no other keys."""
        if not isinstance(d, Mapping):
            raise TakeError(f"take labels {d!r}: expected an object")
        missing = [k for k in ("user", "task", "run") if k not in d]
        extra = sorted(set(d) - {"user", "task", "run", "session", "notes"})
        if missing or extra:
            raise TakeError(f"take labels {dict(d)!r}: " + (f"missing {missing}" if missing else f"unknown {extra}"))
        return cls(d["user"], d["task"], d["run"], d.get("session", 1), d.get("notes", ""))


def digest(obj) -> str:
    """SHA-256 of ``obj``'s canonical JSON (sorted keys, no spaces): what a checksum covers."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode("ascii")).hexdigest()


def with_checksum(obj: Mapping) -> dict:
    """``obj`` plus its ``checksum`` (as ``header.json`` and ``end.json`` are written)."""
    body = {k: v for k, v in obj.items() if k != CHECKSUM_KEY}
    return {**body, CHECKSUM_KEY: digest(body)}


def verified(obj: dict, path: Path, required: bool) -> dict:
    """``obj`` without its checksum, after checking it; TakeError if it does not match (or is required and absent)."""
    stored = obj.get(CHECKSUM_KEY)
    body = {k: v for k, v in obj.items() if k != CHECKSUM_KEY}
    if stored is None and not required:
        return body
    try:
        expected = digest(body)
    except ValueError:  # NaN or Infinity in the file: never written by armnet
        expected = None
    if stored != expected:
        raise TakeError(f"{path}: field {CHECKSUM_KEY!r} " + ("missing" if stored is None else "does not match")
                        + ": the file changed after it was written (disk error, edit); not reading it")
    return body


def normalise_output_lists(output_list, stations: Iterable[int]) -> dict[str, list[int]]:
    """One output list per station (a single list applies to all); checks every item is storable."""
    stations = list(stations)
    if isinstance(output_list, Mapping):
        lists = {int(k): list(v) for k, v in output_list.items()}
    else:
        lists = {s: list(output_list) for s in stations}
    for st, items in lists.items():
        seen: dict[str, int] = {}
        for code in items:
            code = int(code)
            if code in FORMAT_ITEMS:
                continue
            if code not in ITEM_COLUMNS:
                raise TakeError(f"output list of station {st}: item {code} cannot be stored in a take "
                                f"(supported: {sorted(ITEM_COLUMNS)} and formatting items 0, 1)")
            column = ITEM_COLUMNS[code][0]
            if column in seen:
                raise TakeError(f"output list of station {st}: items {seen[column]} and {code} both give {column}")
            seen[column] = code
    return {str(k): [int(c) for c in v] for k, v in sorted(lists.items())}


def stamp_crc(rows: np.ndarray) -> None:
    body = RECORD_DTYPE.itemsize - 4
    raw = rows.view(np.uint8).reshape(len(rows), RECORD_DTYPE.itemsize)
    rows["crc32"] = crc32_rows(raw[:, :body])


def row_crc_ok(raw: np.ndarray) -> np.ndarray:
    """Per row of raw bytes (N, itemsize): sync word right and CRC32 matching."""
    body = RECORD_DTYPE.itemsize - 4
    n = len(raw)
    stored = raw[:, body:].copy().view("<u4").reshape(n)
    sync = raw[:, :2].copy().view("<u2").reshape(n)
    return (sync == ROW_SYNC) & (crc32_rows(raw[:, :body]) == stored)  # zlib.crc32 of every row, vectorised


def check_event(event, path: Path, where: str = "") -> None:
    """An event is an object with a finite number ``t`` and a string ``kind``."""
    if not isinstance(event, Mapping):
        raise TakeError(f"{path}{where}: an event is a JSON object, got {type(event).__name__}")
    t, kind = event.get("t"), event.get("kind")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not np.isfinite(t) or not isinstance(kind, str):
        raise TakeError(f"{path}{where}: an event needs a finite number 't' and a string 'kind', got {dict(event)!r}")


def dtype_descr() -> list:
    """``RECORD_DTYPE`` as JSON: ``np.dtype([tuple(f) for f in descr])`` rebuilds it."""
    out = []
    for name in RECORD_DTYPE.names:
        dt, _ = RECORD_DTYPE.fields[name]
        if dt.subdtype:
            out.append([name, dt.subdtype[0].str, list(dt.subdtype[1])])
        else:
            out.append([name, dt.str])
    return out


def dtype_from_header(header: Mapping) -> np.dtype:
    """The row dtype a header declares (plain numpy: ``np.fromfile(records.bin, dtype, offset=...)``)."""
    return np.dtype([tuple(f[:2]) + ((tuple(f[2]),) if len(f) > 2 else ()) for f in header["records"]["dtype"]])
