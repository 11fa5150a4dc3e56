"""Capture takes: the raw FASTRAK stream with the calibration and labels that interpret it.

A take is a directory ``NAME.take/`` (schema ``armnet-take`` version 1, documented in ``docs/takes.md``):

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

Reading policy: only a partial final row (and, before it, rows a power cut zero-filled: at most ``MAX_TORN_ROWS``)
at the end of an unclosed take is a torn tail from a crash and is dropped (counted in ``Take.dropped_tail_rows``,
``dropped_tail_bytes``). Any other bad run of rows (a bit flip, bytes deleted, duplicated or inserted) is
corruption: by default ``open_take`` raises ``TakeError`` naming the file, the row and its byte offset; the explicit
recovery call ``open_take(path, on_corrupt="skip")`` resynchronises on the rows' sync words and checksums, keeps
every intact row before and after the damage (in sequence order, duplicates once) with a warning, and lists the
sequence numbers lost in ``Take.skipped_rows``. Events follow the same rule: only a partial last line is torn.
"""

from __future__ import annotations

import atexit
import hashlib
import json
import math
import os
import struct
import threading
import time
import warnings
import zlib
from dataclasses import dataclass, field
from datetime import datetime, timezone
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


# ---------------------------------------------------------------------------------------------------- writing


def _digest(obj) -> str:
    """SHA-256 of ``obj``'s canonical JSON (sorted keys, no spaces): what a checksum covers."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode("ascii")).hexdigest()


def with_checksum(obj: Mapping) -> dict:
    """``obj`` plus its ``checksum`` (as ``header.json`` and ``end.json`` are written)."""
    body = {k: v for k, v in obj.items() if k != CHECKSUM_KEY}
    return {**body, CHECKSUM_KEY: _digest(body)}


def _verified(obj: dict, path: Path, required: bool) -> dict:
    """``obj`` without its checksum, after checking it; TakeError if it does not match (or is required and absent)."""
    stored = obj.get(CHECKSUM_KEY)
    body = {k: v for k, v in obj.items() if k != CHECKSUM_KEY}
    if stored is None and not required:
        return body
    try:
        expected = _digest(body)
    except ValueError:  # NaN or Infinity in the file: never written by armnet
        expected = None
    if stored != expected:
        raise TakeError(f"{path}: field {CHECKSUM_KEY!r} " + ("missing" if stored is None else "does not match")
                        + ": the file changed after it was written (disk error, edit); not reading it")
    return body


def _os_error(exc: OSError, path: Path) -> OSError:
    """The same error naming ``path`` (a disk-full write error names no file by itself)."""
    return type(exc)(exc.errno, f"{exc.strerror or exc} (writing take {path.parent})", str(path))


def _atomic_write_json(path: Path, obj: dict) -> None:
    """Write JSON to ``path`` via a temporary file, fsync and ``os.replace`` (never a half-written file)."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(obj, f, indent=2, sort_keys=False, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise _os_error(exc, path) from None
    _fsync_dir(path.parent)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _normalise_output_lists(output_list, stations: Iterable[int]) -> dict[str, list[int]]:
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


def _calibration_dict(calibration) -> dict | None:
    if calibration is None or isinstance(calibration, dict):
        return calibration
    return calibration.to_dict()


def _anchor_dict(anchor) -> dict | None:
    """A stage anchor (``armnet.poses.Poses`` of one frame, or {"pos", "rot"}) as header JSON."""
    if anchor is None or isinstance(anchor, Mapping):
        return None if anchor is None else {"pos": list(anchor["pos"]), "rot": [list(r) for r in anchor["rot"]]}
    return {"pos": np.asarray(anchor.pos, float).reshape(3).tolist(),
            "rot": np.asarray(anchor.rot, float).reshape(3, 3).tolist()}


def records_to_rows(records: Iterable, first_seq: int = 0) -> np.ndarray:
    """Codec ``Record`` objects (``station``, ``status``, ``values`` {item: floats}, ``arrival_s``, optional
    ``device_s``) as checksummed rows of ``RECORD_DTYPE``."""
    records = list(records)
    n = len(records)
    nan3, nan4 = (math.nan,) * 3, (math.nan,) * 4
    station, status, fields, arrival, device, stylus = [], [], [], [], [], []
    cols: dict[str, list] = {"pos": [], "euler_deg": [], "quat": []}
    for i, rec in enumerate(records):
        st = int(rec.station)
        if not 1 <= st <= 255:
            raise TakeError(f"record {i}: station {st} out of range")
        stat = rec.status if isinstance(rec.status, str) else chr(int(rec.status))
        if len(stat) != 1 or ord(stat) > 255:
            raise TakeError(f"record {i}: status {stat!r} is not one byte-sized character")
        got = {"pos": nan3, "euler_deg": nan3, "quat": nan4}
        bits, button = 0, -1
        for code, value in rec.values.items():
            if code in FORMAT_ITEMS:
                continue
            col = ITEM_COLUMNS.get(int(code))
            if col is None:
                raise TakeError(f"record {i} (station {st}): item {code} cannot be stored in a take")
            column, bit = col
            if column == "stylus":
                button = int(round(float(value[0] if isinstance(value, (tuple, list)) else value)))
            else:
                if len(value) != len(got[column]):
                    raise TakeError(f"record {i} (station {st}): item {code} has {len(value)} values, "
                                    f"expected {len(got[column])}")
                got[column] = value
            bits |= bit
        dev = getattr(rec, "device_s", None)
        if dev is not None and not math.isnan(float(dev)):
            bits |= HAS_DEVICE_TIME
        else:
            dev = math.nan
        station.append(st)
        status.append(ord(stat))
        fields.append(bits)
        arrival.append(float(rec.arrival_s))
        device.append(float(dev))
        stylus.append(button)
        for column, value in got.items():
            cols[column].append(value)
    rows = np.zeros(n, dtype=RECORD_DTYPE)
    rows["sync"] = ROW_SYNC
    rows["seq"] = np.arange(first_seq, first_seq + n, dtype=np.uint32)
    if n:
        rows["station"], rows["status"], rows["fields"] = station, status, fields
        rows["arrival_s"], rows["device_s"], rows["stylus"] = arrival, device, stylus
        for column, values in cols.items():
            rows[column] = np.asarray(values, dtype=float)
    _stamp_crc(rows)
    return rows


def _stamp_crc(rows: np.ndarray) -> None:
    body = RECORD_DTYPE.itemsize - 4
    raw = rows.view(np.uint8).reshape(len(rows), RECORD_DTYPE.itemsize)
    rows["crc32"] = crc32_rows(raw[:, :body])


def _row_crc_ok(raw: np.ndarray) -> np.ndarray:
    """Per row of raw bytes (N, itemsize): sync word right and CRC32 matching."""
    body = RECORD_DTYPE.itemsize - 4
    n = len(raw)
    stored = raw[:, body:].copy().view("<u4").reshape(n)
    sync = raw[:, :2].copy().view("<u2").reshape(n)
    return (sync == ROW_SYNC) & (crc32_rows(raw[:, :body]) == stored)  # zlib.crc32 of every row, vectorised


_OPEN_WRITERS: set["TakeWriter"] = set()


@atexit.register
def _flush_open_writers() -> None:
    """At interpreter exit, flush writers never closed (the take stays unclosed: no ``end.json``)."""
    for w in list(_OPEN_WRITERS):
        try:
            w.flush()
        except (OSError, ValueError):
            pass


class TakeWriter:
    """Append-only, crash-safe writer of one take directory.

    ``append(records)`` may be called from any thread. Rows are flushed to disk (flush + fsync) whenever
    ``flush_interval_s`` has passed since the last flush — checked at each ``append`` and by a background timer —
    and on ``close()``. After a crash the take opens with every row up to the last flush.
    """

    def __init__(self, path, *, labels: TakeLabels | Mapping, stations: Mapping[int, str], units: str = "cm",
                 output_list: Mapping[int, list[int]] | list[int] = (2, 4, 1), calibration=None, source: str = "",
                 extra: Mapping | None = None, flush_interval_s: float = 0.5, stage_anchor=None,
                 cycle_s: float | None = None):
        units = take_units(units)
        if not 0 < flush_interval_s <= 1.0:
            raise TakeError(f"flush_interval_s must be in (0, 1] s, got {flush_interval_s}")
        self.path = Path(path)
        labels = labels if isinstance(labels, TakeLabels) else TakeLabels.from_dict(labels)
        stations = {int(k): str(v) for k, v in stations.items()}
        cal_stations = getattr(calibration, "stations", None)
        if isinstance(calibration, Mapping):
            cal_stations = {int(k): v for k, v in calibration.get("stations", {}).items()} or None
        conflicts = {k: v for k, v in stations.items()
                     if cal_stations is not None and k in cal_stations and str(cal_stations[k]) != v}
        if conflicts:  # a subset (the stations the device has on) is fine; another part for a station is not
            raise TakeError(f"{path}: stations {stations} differ from the calibration's {dict(cal_stations)}")
        self.header = {
            "schema": SCHEMA,
            "version": SCHEMA_VERSION,
            "name": labels.name,
            "labels": labels.to_dict(),
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="milliseconds"),
            "source": source,
            "device": {"units": units, "angles": "deg", "output_list": _normalise_output_lists(output_list, stations),
                       **({} if cycle_s is None else {"cycle_s": float(cycle_s)})},
            "stations": {str(k): v for k, v in sorted(stations.items())},
            "calibration": _calibration_dict(calibration),
            "stage_anchor": _anchor_dict(stage_anchor),
            "records": {"file": RECORDS_FILE, "offset": RECORDS_FILE_HEADER.size,
                        "row_bytes": RECORD_DTYPE.itemsize, "dtype": _dtype_descr()},
            "extra": dict(extra or {}),
        }
        try:
            json.dumps(self.header, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise TakeError(f"{path}: header not JSON-able ({exc}); check extra= and calibration=") from None
        if self.path.exists() or self.path.is_symlink():
            raise FileExistsError(17, "a take (or another file) is already there; never overwritten", str(self.path))
        self.path.mkdir(parents=True, exist_ok=False)  # never overwrite a recorded take
        _atomic_write_json(self.path / HEADER_FILE, with_checksum(self.header))
        self._file = open(self.path / RECORDS_FILE, "xb", buffering=1 << 16)
        self._write_rows(RECORDS_FILE_HEADER.pack(RECORDS_MAGIC, RECORDS_VERSION, RECORD_DTYPE.itemsize))
        self._events = None  # events.jsonl, opened by the first add_event
        self._events_pending = False
        self._event_count = 0
        self._lock = threading.Lock()
        self._error: OSError | None = None  # a failed background flush, reported by the next call
        self._rows = 0
        self._flushed_rows = 0
        self._flush_interval = float(flush_interval_s)
        self._last_flush = time.monotonic()
        self._flush_locked()
        self._closed = False
        self._stop = threading.Event()
        self._timer = threading.Thread(target=self._flush_loop, name=f"take-flush:{self.path.name}", daemon=True)
        self._timer.start()
        _OPEN_WRITERS.add(self)

    @property
    def rows_written(self) -> int:
        return self._rows

    @property
    def rows_flushed(self) -> int:
        """Rows known to be on disk (fsynced)."""
        return self._flushed_rows

    def append(self, records: Iterable) -> int:
        """Append codec records; returns the number of rows in the take so far."""
        return self._append(lambda seq: records_to_rows(records, first_seq=seq))

    def _append(self, make_rows) -> int:
        with self._lock:
            if self._closed:
                raise TakeError(f"{self.path}: append after close")
            self._raise_background_error()
            rows = make_rows(self._rows)
            self._write_rows(rows.tobytes())
            self._rows += len(rows)
            if time.monotonic() - self._last_flush >= self._flush_interval:
                self._flush_locked()
            return self._rows

    def _write_rows(self, data: bytes) -> None:
        try:
            self._file.write(data)
        except OSError as exc:  # disk full, device gone: say which take
            raise _os_error(exc, self.path / RECORDS_FILE) from None

    def add_event(self, event: Mapping) -> None:
        """Append a task event (``{"t": seconds on the records' arrival clock, "kind": str, ...}``, JSON-able) to
        ``events.jsonl`` (with its sequence number and digest); flushed with the rows."""
        epath = self.path / EVENTS_FILE
        with self._lock:
            if self._closed:
                raise TakeError(f"{self.path}: event after close")
            line = _event_line(event, epath, seq=self._event_count)
            try:
                if self._events is None:
                    self._events = open(epath, "x", encoding="utf-8")
                self._events.write(line)
            except OSError as exc:
                raise _os_error(exc, epath) from None
            self._event_count += 1
            self._events_pending = True

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise _os_error(exc, self.path / RECORDS_FILE) from None
        if self._events is not None:
            try:
                self._events.flush()
                os.fsync(self._events.fileno())
            except OSError as exc:
                raise _os_error(exc, self.path / EVENTS_FILE) from None
        self._events_pending = False
        self._flushed_rows = self._rows
        self._last_flush = time.monotonic()

    def _raise_background_error(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise TakeError(f"{self.path / RECORDS_FILE}: flushing failed: {err}") from err

    def _flush_loop(self) -> None:
        while not self._stop.wait(self._flush_interval / 2):
            with self._lock:
                if self._closed:
                    return
                pending = self._flushed_rows != self._rows or self._events_pending
                if pending and time.monotonic() - self._last_flush >= self._flush_interval:
                    try:
                        self._flush_locked()
                    except OSError as exc:  # disk full, device gone: tell the recorder at its next call
                        self._error = exc

    def close(self) -> None:
        """Flush everything and mark the take complete (``end.json``). Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._flush_locked()
            self._file.close()
            if self._events is not None:
                self._events.close()
            self._closed = True
        _OPEN_WRITERS.discard(self)
        self._stop.set()
        if self._timer is not threading.current_thread():
            self._timer.join(timeout=2.0)
        _atomic_write_json(self.path / END_FILE, with_checksum({
            "rows": self._rows, "events": self._event_count,
            "closed_utc": datetime.now(timezone.utc).isoformat(timespec="milliseconds")}))

    def __enter__(self) -> "TakeWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_event(event, path: Path, where: str = "") -> None:
    """An event is an object with a finite number ``t`` and a string ``kind``."""
    if not isinstance(event, Mapping):
        raise TakeError(f"{path}{where}: an event is a JSON object, got {type(event).__name__}")
    t, kind = event.get("t"), event.get("kind")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not np.isfinite(t) or not isinstance(kind, str):
        raise TakeError(f"{path}{where}: an event needs a finite number 't' and a string 'kind', got {dict(event)!r}")


def _event_line(event: Mapping, path: Path, seq: int) -> str:
    """One line of ``events.jsonl``: the checked event plus its sequence number and digest."""
    _check_event(event, path)
    reserved = {EVENT_SEQ, EVENT_CHECK} & set(event)
    if reserved:
        raise TakeError(f"{path}: event keys {sorted(reserved)} are reserved")
    body = {**event, EVENT_SEQ: seq}
    try:
        return json.dumps({**body, EVENT_CHECK: _digest(body)[7:23]}, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise TakeError(f"{path}: event not JSON-able ({exc})") from None


def read_events(path, *, version: int | None = None, closed_count: int | None = None) -> list[dict]:
    """The task events of a take directory (``[]`` when it has none), without their ``_seq``/``_check`` keys.

    Only a partial last line (the recorder was killed mid-write) is torn and dropped, and only in an unclosed take;
    any other line that is not a valid event, fails its digest or breaks the sequence is an error naming the file
    and line. ``version`` (default: from the header) says whether digests are required (schema 3);
    ``closed_count`` (end.json's ``events``) is the number a closed take must have."""
    path = Path(path)
    epath = path / EVENTS_FILE
    if version is None:
        try:
            version = int(_read_json(path / HEADER_FILE, "take header").get("version", 1))
        except (TakeError, TypeError, ValueError):
            version = SCHEMA_VERSION
    try:
        text = epath.read_text(encoding="utf-8")
    except FileNotFoundError:
        text = ""
    except (OSError, UnicodeDecodeError) as exc:
        raise TakeError(f"{epath}: unreadable ({getattr(exc, 'strerror', None) or exc})") from None
    lines = text.split("\n")
    last = lines.pop()  # "" when the file ends with a newline
    events = []
    for i, line in enumerate(lines, 1):
        events.append(_parse_event_line(line, epath, i, len(events), version))
    if last:  # no newline after the last line: torn only if it is an incomplete JSON object
        try:
            obj, end = json.JSONDecoder().raw_decode(last)
        except ValueError:
            obj, end = None, 0
        if obj is not None:  # a whole event that lost its newline, or one followed by foreign bytes
            if end != len(last):
                raise TakeError(f"{epath}: line {len(lines) + 1} has bytes after the event")
            events.append(_parse_event_line(last, epath, len(lines) + 1, len(events), version))
        elif closed_count is not None:
            raise TakeError(f"{epath}: line {len(lines) + 1} is cut short, but the take was closed")
    if closed_count is not None and len(events) != closed_count:
        raise TakeError(f"{epath}: {len(events)} events, but {END_FILE} says {closed_count}")
    return events


def _parse_event_line(line: str, epath: Path, lineno: int, seq: int, version: int) -> dict:
    where = f": line {lineno}"
    try:
        obj = json.loads(line)
    except ValueError as exc:
        raise TakeError(f"{epath}{where} is not a task event ({exc})") from None
    _check_event(obj, epath, where + " is not a task event:")
    body = {k: v for k, v in obj.items() if k != EVENT_CHECK}
    if EVENT_CHECK in obj or version >= CHECKSUMS_SINCE:
        try:
            expected = _digest(body)[7:23]
        except ValueError:
            expected = None
        if obj.get(EVENT_CHECK) != expected:
            raise TakeError(f"{epath}{where}: field {EVENT_CHECK!r} does not match (the line changed after it "
                            f"was written)")
        if body.get(EVENT_SEQ) != seq:
            raise TakeError(f"{epath}{where}: field {EVENT_SEQ!r} is {body.get(EVENT_SEQ)!r}, expected {seq} "
                            f"(a line is missing or repeated)")
    return {k: v for k, v in body.items() if k != EVENT_SEQ}


def _dtype_descr() -> list:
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


# ---------------------------------------------------------------------------------------------------- reading


@dataclass
class Take:
    """One take read back: ``header`` (dict), ``rows`` (structured array of ``RECORD_DTYPE``, in file order)."""

    path: Path
    header: dict
    rows: np.ndarray
    complete: bool
    dropped_tail_rows: int = 0
    dropped_tail_bytes: int = 0
    skipped_rows: list[int] = field(default_factory=list)  # sequence numbers lost to corruption (on_corrupt="skip")
    end: dict | None = None  # end.json (without its checksum) of a closed take

    @property
    def events(self) -> list[dict]:
        """Task events recorded with the take (``events.jsonl``), e.g. ``{"t", "kind", "object", "hand"}``."""
        count = self.end.get("events") if self.end else None
        return read_events(self.path, version=self.header.get("version", 1), closed_count=count)

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def name(self) -> str:
        return self.header["name"]

    @property
    def labels(self) -> TakeLabels:
        return TakeLabels.from_dict(self.header["labels"])

    @property
    def units(self) -> str:
        return self.header["device"]["units"]

    @property
    def stations(self) -> dict[int, str]:
        """Station number -> body part."""
        return {int(k): v for k, v in self.header["stations"].items()}

    def output_list(self, station: int) -> list[int]:
        return list(self.header["device"]["output_list"][str(station)])

    def station_rows(self, station: int) -> np.ndarray:
        return self.rows[self.rows["station"] == station]

    def columns(self) -> dict[str, np.ndarray]:
        """Flat columns (``pos_x`` … ``quat_3``) for ``pandas.DataFrame(take.columns())``."""
        out: dict[str, np.ndarray] = {}
        for name in RECORD_DTYPE.names:
            col = self.rows[name]
            if col.ndim == 1:
                out[name] = col
            else:
                suffixes = "xyz" if name == "pos" else range(col.shape[1])
                for j, s in enumerate(suffixes):
                    out[f"{name}_{s}"] = col[:, j]
        return out

    def calibration(self):
        """The header's calibration as ``armnet.body.Calibration``."""
        from armnet.body import Calibration

        d = self.header.get("calibration")
        if d is None:
            raise TakeError(f"{self.path / HEADER_FILE}: the take has no calibration")
        try:
            return Calibration.from_dict(d)
        except ValueError as exc:
            raise TakeError(f"{self.path / HEADER_FILE}: {exc}") from None

    def stage_anchor(self):
        """The stage frame the take was recorded in (``armnet.poses.Poses``, one frame) or None: the header field
        (schema 2), or ``extra["stage_anchor"]`` of a version-1 take."""
        from armnet.poses import Poses

        a = self.header.get("stage_anchor")
        if a is None and self.header.get("version", 1) < 2:
            a = (self.header.get("extra") or {}).get("stage_anchor")
        if not a:
            return None
        try:
            return Poses(np.asarray(a["pos"], float).reshape(1, 3), np.asarray(a["rot"], float).reshape(1, 3, 3))
        except (KeyError, TypeError, ValueError) as exc:
            raise TakeError(f"{self.path / HEADER_FILE}: bad stage_anchor ({exc})") from None

    def active_stations(self) -> list[int]:
        """The device's active stations: those with an output list in the header, else those in the rows."""
        lists = sorted(int(k) for k in self.header["device"]["output_list"])
        present = set(np.unique(self.rows["station"]).tolist())
        return lists if present <= set(lists) else sorted(present)

    def device_times(self):
        """Each row's sample index and device time, derived from the arrival times (``armnet.device_clock``);
        computed once per opened take."""
        cached = getattr(self, "_device_times", None)
        if cached is None:
            from armnet.device_clock import CYCLE_S, device_times

            try:
                cycle = float(self.header["device"].get("cycle_s", CYCLE_S))  # a synthetic take declares its own
                cached = device_times(self.rows["station"], self.rows["arrival_s"], self.active_stations(),
                                      cycle_s=cycle)
            except ValueError as exc:
                raise TakeError(f"{self.path / RECORDS_FILE}: {exc}") from None
            self._device_times = cached
        return cached

    def frames(self, stations: Iterable[int] | None = None):
        """The take's complete frames of ``stations`` (default: the calibration's, else all) on the device clock:
        ``armnet.spine.Frames`` (sensor poses in metres, device times, the rows they came from)."""
        from armnet.spine import frames_from_rows

        if stations is None:
            cal = self.header.get("calibration") or {}
            stations = [int(k) for k in cal.get("stations", {})] or self.active_stations()
        stations = [s for s in sorted(set(int(s) for s in stations)) if np.any(self.rows["station"] == s)]
        if not stations:
            raise TakeError(f"{self.path}: no records of the wanted stations")
        try:
            return frames_from_rows(self.rows, self.units, stations, clock=self.device_times())
        except ValueError as exc:
            raise TakeError(f"{self.path / RECORDS_FILE}: {exc}") from None

    def station_poses(self, station: int):
        """One station's samples: arrival times (N,) seconds and sensor Poses in the transmitter frame, metres
        (rotation from the quaternion if every row has one, else Euler angles; via
        ``armnet.fastrak.sensor_poses.values_to_poses``)."""
        from armnet.fastrak.sensor_poses import values_to_poses

        rows = self.station_rows(station)
        if not len(rows):
            raise TakeError(f"{self.path}: no records for station {station}")
        fields = rows["fields"]
        values = {}
        if np.all(fields & HAS_POS):
            values[2] = rows["pos"] * UNITS_TO_M[self.units] / UNITS_TO_M["cm"]
        if np.all(fields & HAS_QUAT):
            values[11] = rows["quat"]
        elif np.all(fields & HAS_EULER):
            values[4] = rows["euler_deg"]
        if not values:
            raise TakeError(f"{self.path}: station {station} has rows without position or orientation")
        return rows["arrival_s"].astype(float), values_to_poses(values, "cm")

    def sensor_track(self, stations: Iterable[int] | None = None):
        """The take as an ``armnet.poses.SensorTrack`` (transmitter frame, metres).

        Time base: the arrival times of the highest station (the last of each continuous-mode cycle); every other
        station contributes its latest sample at or before each time, as the live path takes the newest complete
        frame. Times before every station has reported are dropped. Buttons come from item 16 where recorded."""
        from armnet.poses import Poses, SensorTrack

        wanted = sorted(set(int(s) for s in (stations if stations is not None else np.unique(self.rows["station"]))))
        if not wanted:
            raise TakeError(f"{self.path}: no records")
        per = {s: self.station_poses(s) for s in wanted}
        t = per[wanted[-1]][0]
        if np.isnan(t).any():
            raise TakeError(f"{self.path}: records without arrival times")
        start = max(ts[0] for ts, _ in per.values())
        t = t[t >= start]
        out, buttons = {}, {}
        for s, (ts, poses) in per.items():
            i = np.searchsorted(ts, t, side="right") - 1
            out[s] = Poses(poses.pos[i], poses.rot[i])
            rows = self.station_rows(s)
            if np.all(rows["fields"] & HAS_STYLUS):
                buttons[s] = rows["stylus"][i].astype(int)
        return SensorTrack(t, out, buttons)

    def body_frames(self, calibration=None):
        """``(t, parts)``: every calibrated body part in the torso frame (``armnet.body.body_in_torso_frame``) on
        the ``sensor_track`` time base. ``calibration`` overrides the header's (e.g. re-measured offsets)."""
        from armnet.body import body_in_torso_frame

        cal = calibration if calibration is not None else self.calibration()
        track = self.sensor_track([s for s in cal.stations if np.any(self.rows["station"] == s)])
        return track.t, body_in_torso_frame(track.stations, cal)

    def to_records(self) -> list:
        """The rows as ``armnet.fastrak.codec.Record`` objects, item codes as in the header's output lists."""
        from armnet.fastrak.codec import Record

        lists = {int(k): v for k, v in self.header["device"]["output_list"].items()}
        out = []
        for row in self.rows:
            station = int(row["station"])
            values: dict[int, tuple[float, ...]] = {}
            for code in lists.get(station, DEFAULT_CODES):  # a station the header has no list for: every field
                if code in FORMAT_ITEMS:
                    continue
                column, bit = ITEM_COLUMNS[code]
                if row["fields"] & bit:  # extended/binary codes are reported under their ASCII code, as the codec does
                    values[ASCII_CODE.get(code, code)] = (float(row["stylus"]),) if column == "stylus" else tuple(
                        float(v) for v in row[column])
            out.append(Record(station=station, status=chr(int(row["status"])), values=values,
                              arrival_s=float(row["arrival_s"])))
        return out


def _read_json(path: Path, what: str) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TakeError(f"{path}: missing ({what})") from None
    except IsADirectoryError:
        raise TakeError(f"{path}: a directory where the take's {what} file should be") from None
    except UnicodeDecodeError:
        raise TakeError(f"{path}: not UTF-8 text, so not a take {what}") from None
    except OSError as exc:
        raise TakeError(f"{path}: unreadable {what} ({exc.strerror or exc})") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TakeError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}); truncated or foreign?") from None
    if not isinstance(obj, dict):
        raise TakeError(f"{path}: expected a JSON object for the {what}")
    return obj


def read_header(path) -> dict:
    """Read and check a take's ``header.json``: schema name, version, checksum (schema 3), and the type and range
    of every field readers rely on; the returned header has no ``checksum`` key."""
    path = Path(path)
    if not path.is_dir():
        raise TakeError(f"{path}: not a take directory (a take is a folder NAME{TAKE_SUFFIX} with {HEADER_FILE})")
    hpath = path / HEADER_FILE
    header = _read_json(hpath, "take header")
    if header.get("schema") != SCHEMA:
        raise TakeError(f"{hpath}: schema {header.get('schema')!r}, not {SCHEMA!r}: a foreign file")
    version = header.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise TakeError(f"{hpath}: bad schema version {version!r}")
    if version > SCHEMA_VERSION:
        raise TakeError(f"{hpath}: schema version {version} is newer than this armnet reads ({SCHEMA_VERSION})")
    header = _verified(header, hpath, required=version >= CHECKSUMS_SINCE)
    _check_header(header, hpath)
    return header


def _check_header(header: dict, hpath: Path) -> None:
    """Types and ranges of the header's fields; TakeError naming the field."""
    def fail(key: str, problem: str):
        raise TakeError(f"{hpath}: field {key!r} {problem}")

    def want(key: str, value, types, what: str):
        if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)) \
                or not isinstance(value, types):
            fail(key, f"is {value!r}, expected {what}")
        return value

    for key in ("name", "labels", "device", "stations", "records"):
        if key not in header:
            raise TakeError(f"{hpath}: missing field {key!r}")
    try:
        labels = TakeLabels.from_dict(header["labels"])
    except TakeError as exc:
        raise TakeError(f"{hpath}: field 'labels': {exc}") from None
    if header["name"] != labels.name:
        fail("name", f"is {header['name']!r}, but the labels say {labels.name!r}")
    for key in ("created_utc", "source"):
        if key in header:
            want(key, header[key], str, "text")
    if "extra" in header:
        want("extra", header["extra"], dict, "an object")
    for key in ("device", "stations", "records"):
        if not isinstance(header[key], Mapping):
            raise TakeError(f"{hpath}: field {key!r} is not an object")
    device = header["device"]
    if device.get("units") not in UNITS_TO_M:
        raise TakeError(f"{hpath}: field 'device.units': unknown units {device.get('units')!r}")
    if device.get("angles", "deg") != "deg":
        fail("device.angles", f"is {device.get('angles')!r}, expected 'deg'")
    lists = device.get("output_list")
    if not isinstance(lists, Mapping):
        raise TakeError(f"{hpath}: field 'device.output_list' is missing or not an object")
    for st, items in lists.items():
        key = f"device.output_list.{st}"
        if not (isinstance(st, str) and st.isdigit() and 1 <= int(st) <= 255):
            fail(key, "is not a station number")
        if not isinstance(items, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in items):
            fail(key, f"is {items!r}, expected a list of item codes")
    try:
        _normalise_output_lists({int(k): v for k, v in lists.items()}, ())
    except TakeError as exc:
        fail("device.output_list", str(exc))
    stations = header["stations"]
    for st, part in stations.items():
        if not (isinstance(st, str) and st.isdigit() and 1 <= int(st) <= 255):
            fail(f"stations.{st}", "is not a station number")
        if not isinstance(part, str) or name_problem(part) is not None:
            fail(f"stations.{st}", f"is {part!r}, expected a body-part name")
    records = header["records"]
    if records.get("row_bytes") != RECORD_DTYPE.itemsize:
        raise TakeError(f"{hpath}: field 'records.row_bytes': rows of {records.get('row_bytes')} bytes, expected "
                        f"{RECORD_DTYPE.itemsize}")
    if records.get("file", RECORDS_FILE) != RECORDS_FILE:
        fail("records.file", f"is {records.get('file')!r}, expected {RECORDS_FILE!r}")
    if records.get("offset", RECORDS_FILE_HEADER.size) != RECORDS_FILE_HEADER.size:
        fail("records.offset", f"is {records.get('offset')!r}, expected {RECORDS_FILE_HEADER.size}")
    if "dtype" in records and records["dtype"] != _dtype_descr():
        fail("records.dtype", "is not the row layout this armnet writes")
    if "cycle_s" in device:
        cycle = device["cycle_s"]
        if isinstance(cycle, bool) or not isinstance(cycle, (int, float)) or not 1e-5 <= cycle <= 10.0:
            fail("device.cycle_s", f"is {cycle!r}, expected seconds within 1e-05..10")
    anchor = header.get("stage_anchor")
    if anchor is not None:
        try:
            pos = np.asarray(anchor["pos"], float)
            rot = np.asarray(anchor["rot"], float)
            ok = pos.shape == (3,) and rot.shape == (3, 3) and np.isfinite(pos).all() and np.isfinite(rot).all()
        except (KeyError, TypeError, ValueError, IndexError):
            ok = False
        if not ok:
            fail("stage_anchor", f"is {anchor!r}, expected null or {{'pos': 3 numbers, 'rot': 3x3 numbers}}")
    cal = header.get("calibration")
    if cal is not None:
        from armnet.body import Calibration

        want("calibration", cal, dict, "an object or null")
        try:
            calibration = Calibration.from_dict(cal)
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            fail("calibration", f"is not a calibration ({type(exc).__name__}: {exc})")
        conflicts = {k: v for k, v in stations.items() if int(k) in calibration.stations
                     and calibration.stations[int(k)] != v}
        if conflicts:
            fail("stations", f"{conflicts} differ from the calibration's {calibration.stations}")


def _row_problems(raw: np.ndarray) -> np.ndarray:
    """Per aligned row: True if it is intact (sync word, CRC32, sequence number = its index)."""
    ok = _row_crc_ok(raw)
    if len(raw):
        ok &= raw[:, 6:10].copy().view("<u4").reshape(len(raw)) == np.arange(len(raw), dtype=np.uint32)
    return ok


def _torn_rows(raw: np.ndarray, last_good: int) -> int | None:
    """Full rows after ``last_good`` if they look like a write cut short by a crash or a power cut (the first may
    hold data then zeros, later ones only zeros; at most MAX_TORN_ROWS); None if they do not."""
    tail = raw[last_good + 1:]
    if len(tail) > MAX_TORN_ROWS:
        return None
    if len(tail) and (tail[0, -4:].any() or tail[1:].any()):
        return None
    return len(tail)


_SYNC_BYTES = struct.pack("<H", ROW_SYNC)


def _torn_start(part: bytes, seq: int) -> bool:
    """Can ``part`` be the first bytes of row ``seq`` as the writer wrote it (sync word and sequence number so
    far), or zeros a power cut left?"""
    if not part.strip(b"\0"):
        return True
    seq_bytes = struct.pack("<I", seq & 0xFFFFFFFF)  # bytes 6..9 of a row (after sync, station, status, ...)
    return part[:2] == _SYNC_BYTES[:len(part)] and part[6:10] == seq_bytes[:max(0, len(part) - 6)]


def _recover_rows(data: bytes, start: int) -> tuple[np.ndarray, int]:
    """Every intact row in ``data[start:]`` found by its sync word and CRC32 (so rows after deleted or inserted
    bytes are found again), in increasing sequence order (a repeated row once); (rows, end of the last one)."""
    rs = RECORD_DTYPE.itemsize
    body = rs - 4
    found: list[bytes] = []
    pos, end, last_seq = start, start, -1
    while pos + rs <= len(data):
        if data[pos:pos + 2] == _SYNC_BYTES and zlib.crc32(data[pos:pos + body]) == \
                int.from_bytes(data[pos + body:pos + rs], "little"):
            seq = int.from_bytes(data[pos + 6:pos + 10], "little")
            if seq > last_seq:
                found.append(data[pos:pos + rs])
                last_seq = seq
            pos = end = pos + rs
            continue
        nxt = data.find(_SYNC_BYTES, pos + 1)
        if nxt < 0:
            break
        pos = nxt
    rows = np.frombuffer(b"".join(found), dtype=RECORD_DTYPE).copy() if found else np.zeros(0, RECORD_DTYPE)
    return rows, end


def open_take(path, on_corrupt: str = "raise") -> Take:
    """Read a take directory. See the module docstring for the torn-tail and corruption policy:
    ``on_corrupt="skip"`` is the explicit recovery call (rows before and after any damage, with a warning)."""
    if on_corrupt not in ("raise", "skip"):
        raise ValueError(f"on_corrupt must be 'raise' or 'skip', got {on_corrupt!r}")
    path = Path(path)
    header = read_header(path)
    version = header["version"]
    end_path = path / END_FILE
    end = None
    if end_path.exists() or end_path.is_symlink():
        end = _verified(_read_json(end_path, "end marker"), end_path, required=version >= CHECKSUMS_SINCE)
        for key in ("rows", "events"):
            v = end.get(key, 0)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise TakeError(f"{end_path}: field {key!r} is {v!r}, expected a count")
    complete = end is not None
    rpath = path / RECORDS_FILE
    try:
        data = rpath.read_bytes()
    except FileNotFoundError:
        if complete:
            raise TakeError(f"{rpath}: missing, but {END_FILE} says the take was closed") from None
        return Take(path, header, np.zeros(0, RECORD_DTYPE), complete=False)
    except IsADirectoryError:
        raise TakeError(f"{rpath}: a directory where the take's records file should be") from None
    except OSError as exc:
        raise TakeError(f"{rpath}: unreadable ({exc.strerror or exc})") from None
    fh = RECORDS_FILE_HEADER.size
    if len(data) < fh:
        if complete:
            raise TakeError(f"{rpath}: truncated file header ({len(data)} of {fh} bytes)")
        return Take(path, header, np.zeros(0, RECORD_DTYPE), complete=False, dropped_tail_bytes=len(data))
    magic, rversion, row_bytes = RECORDS_FILE_HEADER.unpack_from(data)
    if magic != RECORDS_MAGIC:
        raise TakeError(f"{rpath}: starts with {magic!r}, not {RECORDS_MAGIC!r}: not an armnet records file")
    if rversion > RECORDS_VERSION or row_bytes != RECORD_DTYPE.itemsize:
        raise TakeError(f"{rpath}: records version {rversion} with {row_bytes}-byte rows; this armnet reads "
                        f"version <= {RECORDS_VERSION} with {RECORD_DTYPE.itemsize}-byte rows")
    n, tail = divmod(len(data) - fh, row_bytes)
    raw = np.frombuffer(data, dtype=np.uint8, count=n * row_bytes, offset=fh).reshape(n, row_bytes)
    ok = _row_problems(raw)
    rows = raw.copy().view(RECORD_DTYPE).reshape(n)
    good = np.flatnonzero(ok)
    last_good = int(good[-1]) if len(good) else -1
    inner = np.flatnonzero(~ok[:last_good + 1])
    torn = _torn_rows(raw, last_good)
    problem = None
    if len(inner):
        where = ", ".join(str(i) for i in inner[:5]) + (" …" if len(inner) > 5 else "")
        problem = (f"corrupt row {inner[0]} (byte {fh + inner[0] * row_bytes}; checksum, sync or sequence wrong; "
                   f"{len(inner)} bad row(s) before row {last_good}: {where})")
    elif torn is None:
        k = n - last_good - 1
        problem = (f"the last {k} rows (from row {last_good + 1}, byte {fh + (last_good + 1) * row_bytes}) fail their "
                   f"checks and are not a torn write (only a partial last row, or a zero-filled one, is)")
    elif tail and not _torn_start(data[len(data) - tail:], n):
        problem = (f"the partial last row (byte {len(data) - tail}, {tail} bytes) is not the start of row {n}: "
                   f"not a torn write")
    elif complete and (tail or torn):
        problem = (f"the take was closed with {end.get('rows')} rows but the file ends in a torn or corrupt row "
                   f"(row {last_good + 1}, {tail} stray bytes)")
    elif complete and end.get("rows") != n:
        problem = f"{n} rows, but {END_FILE} says {end.get('rows')}"
    if problem is None:
        return Take(path, header, rows[ok], complete, dropped_tail_rows=torn or 0, dropped_tail_bytes=tail, end=end)
    if on_corrupt == "raise":
        raise TakeError(f"{rpath}: {problem}; open_take(..., on_corrupt='skip') recovers the intact rows before "
                        f"and after it")
    rows, stop = _recover_rows(data, fh)
    seqs = rows["seq"].astype(np.int64)
    expected = max(int(seqs[-1]) + 1 if len(seqs) else 0, end.get("rows", 0) if end else 0)
    lost = np.setdiff1d(np.arange(expected), seqs)
    dropped_rows, dropped_bytes = divmod(len(data) - stop, row_bytes)
    where = ", ".join(str(i) for i in lost[:5]) + (" …" if len(lost) > 5 else "")
    warnings.warn(f"{rpath}: {problem}; recovered {len(rows)} intact row(s), skipped {len(lost)} corrupt row(s)"
                  + (f": {where}" if len(lost) else ""), stacklevel=2)
    return Take(path, header, rows, complete, dropped_tail_rows=dropped_rows, dropped_tail_bytes=dropped_bytes,
                skipped_rows=[int(i) for i in lost], end=end)


# ---------------------------------------------------------------------------------------------------- synthesis


def write_take_from_track(path, track, calibration, labels: TakeLabels | Mapping, *, units: str = "cm",
                          stations: Mapping[int, str] | None = None, source: str = "", extra: Mapping | None = None,
                          codes=(2, 4, 11)) -> Path:
    """Write a ``SensorTrack`` (BVH through virtual sensors, procedural motion) as a take: one record per sample
    and station, stamped with ``track.t``, with the values ``armnet.fastrak.sensor_poses.track_to_record_values``
    gives (what a device would report: ``units``, degrees, quaternions). Buttons become item 16 where the track has
    them. ``stations`` defaults to the calibration's."""
    from armnet.fastrak.sensor_poses import track_to_record_values

    units = take_units(units)
    if units not in DEVICE_UNITS:
        raise TakeError(f"units {units!r}: a FASTRAK reports 'cm' or 'in'")
    if stations is None:
        if calibration is None:
            raise TakeError("write_take_from_track: give stations= when there is no calibration")
        stations = calibration.stations if not isinstance(calibration, Mapping) else {
            int(k): v for k, v in calibration["stations"].items()}
    missing = sorted(set(track.stations) - set(int(k) for k in stations))
    if missing:
        raise TakeError(f"{path}: the track has station(s) {missing} that the station map does not name")
    codes = tuple(int(c) for c in codes)
    bad = [c for c in codes if c not in ITEM_COLUMNS or ITEM_COLUMNS[c][0] == "stylus"]
    if bad:
        raise TakeError(f"write_take_from_track: codes {bad} are not pose items a take stores (2, 4, 11)")
    output = {s: [*codes, *([16] if s in track.buttons else []), 1] for s in track.stations}
    values = track_to_record_values(track, DEVICE_UNITS[units], codes)
    dt = float(np.median(np.diff(track.t))) if len(track.t) > 1 else 1.0 / 120.0
    with TakeWriter(path, labels=labels, stations=stations, units=units, output_list=output,
                    calibration=calibration, source=source, extra=extra, cycle_s=dt / len(track.stations)) as w:
        w._append(lambda seq: _rows_from_values(values, track, codes, seq))
    return Path(path)


def _rows_from_values(values: dict[int, dict[int, np.ndarray]], track, codes, first_seq: int) -> np.ndarray:
    """Rows for every sample and station (stations in order within a sample), vectorised: what
    ``records_to_rows(track_to_records(...))`` gives, without a Record object per row."""
    stations = sorted(values)
    n, k = len(track.t), len(stations)
    rows = np.zeros(n * k, dtype=RECORD_DTYPE)
    rows["sync"] = ROW_SYNC
    rows["seq"] = np.arange(first_seq, first_seq + n * k, dtype=np.uint32)
    rows["status"] = ord(" ")
    rows["arrival_s"] = np.repeat(np.asarray(track.t, dtype=float), k)
    rows["device_s"] = np.nan
    for col in ("pos", "euler_deg", "quat"):
        rows[col] = np.nan
    rows["stylus"] = -1
    for j, s in enumerate(stations):
        view = rows[j::k]
        view["station"] = s
        bits = 0
        for code in codes:
            column, bit = ITEM_COLUMNS[code]
            view[column] = values[s][code]
            bits |= bit
        if s in track.buttons:
            view["stylus"] = np.rint(values[s][16][:, 0]).astype(np.int16)
            bits |= HAS_STYLUS
        view["fields"] = bits
    _stamp_crc(rows)
    return rows
