"""Writing takes: :class:`TakeWriter` (append-only, crash-safe, from any thread) and
:func:`write_take_from_track` (a ``SensorTrack`` as a take, vectorised). The format is :mod:`armnet.takes.format`.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from armnet.takes.format import (
    DEVICE_UNITS,
    END_FILE,
    EVENT_CHECK,
    EVENT_SEQ,
    EVENTS_FILE,
    FORMAT_ITEMS,
    HAS_DEVICE_TIME,
    HAS_STYLUS,
    HEADER_FILE,
    ITEM_COLUMNS,
    RECORD_DTYPE,
    RECORDS_FILE,
    RECORDS_FILE_HEADER,
    RECORDS_MAGIC,
    RECORDS_VERSION,
    ROW_SYNC,
    SCHEMA,
    SCHEMA_VERSION,
    TakeError,
    TakeLabels,
    check_event,
    digest,
    dtype_descr,
    normalise_output_lists,
    stamp_crc,
    take_units,
    with_checksum,
)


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
    stamp_crc(rows)
    return rows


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
            "device": {"units": units, "angles": "deg", "output_list": normalise_output_lists(output_list, stations),
                       **({} if cycle_s is None else {"cycle_s": float(cycle_s)})},
            "stations": {str(k): v for k, v in sorted(stations.items())},
            "calibration": _calibration_dict(calibration),
            "stage_anchor": _anchor_dict(stage_anchor),
            "records": {"file": RECORDS_FILE, "offset": RECORDS_FILE_HEADER.size,
                        "row_bytes": RECORD_DTYPE.itemsize, "dtype": dtype_descr()},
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
        self._on_disk = threading.Condition(self._lock)  # notified by every flush (wait_flushed)
        self._error: OSError | None = None  # a failed background flush, reported by the next call
        self._rows = 0
        self._flushed_rows = 0
        self._flush_interval = float(flush_interval_s)
        self._last_flush = time.monotonic()
        with self._lock:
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
        self._on_disk.notify_all()

    def wait_flushed(self, timeout_s: float) -> bool:
        """Wait until every row and event appended so far is on disk (the background flush, at most
        ``flush_interval_s`` after the last append); False if that took longer than ``timeout_s`` seconds."""
        with self._lock:
            return self._on_disk.wait_for(lambda: self._closed or (self._flushed_rows == self._rows
                                                                    and not self._events_pending), timeout_s)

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


def _event_line(event: Mapping, path: Path, seq: int) -> str:
    """One line of ``events.jsonl``: the checked event plus its sequence number and digest."""
    check_event(event, path)
    reserved = {EVENT_SEQ, EVENT_CHECK} & set(event)
    if reserved:
        raise TakeError(f"{path}: event keys {sorted(reserved)} are reserved")
    body = {**event, EVENT_SEQ: seq}
    try:
        return json.dumps({**body, EVENT_CHECK: digest(body)[7:23]}, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise TakeError(f"{path}: event not JSON-able ({exc})") from None


def write_take_from_track(path, track, calibration, labels: TakeLabels | Mapping, *, units: str = "cm",
                          stations: Mapping[int, str] | None = None, source: str = "", extra: Mapping | None = None,
                          codes=(2, 4, 11), stage_anchor=None) -> Path:
    """Write a ``SensorTrack`` (BVH through virtual sensors, procedural motion) as a take: one record per sample
    and station, stamped with ``track.t``, with the values ``armnet.fastrak.sensor_poses.track_to_record_values``
    gives (what a device would report: ``units``, degrees, quaternions). Buttons become item 16 where the track has
    them. ``stations`` defaults to the calibration's; ``stage_anchor`` as for :class:`TakeWriter`."""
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
                    calibration=calibration, source=source, extra=extra, cycle_s=dt / len(track.stations),
                    stage_anchor=stage_anchor) as w:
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
    stamp_crc(rows)
    return rows


class RecordWindow:
    """The records of the first ``seconds`` (None: all) on the records' own clock (``Record.arrival_s``: the host's
    clock for a device on a serial port or pty, the device's for an in-process ``fastrak://`` one), from the
    first record given: a take of a fixed length however busy the host is (``armnet record --seconds``, the add-on's
    *Stop after*). ``done`` once a record past the end has been seen."""

    def __init__(self, seconds: float | None) -> None:
        self.seconds = seconds
        self.start: float | None = None
        self.done = False

    def keep(self, records: list) -> list:
        if self.seconds is None or not records:
            return records
        if self.start is None:
            self.start = records[0].arrival_s
        end = self.start + self.seconds
        kept = [r for r in records if r.arrival_s < end]
        self.done = self.done or len(kept) < len(records)
        return kept
