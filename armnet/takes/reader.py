"""Reading takes: :func:`open_take` gives a :class:`Take` (header, rows, events, and the take's frames on the
device clock). The format is :mod:`armnet.takes.format`.

Reading policy: only a partial final row (and, before it, rows a power cut zero-filled: at most ``MAX_TORN_ROWS``)
at the end of an unclosed take is a torn tail from a crash and is dropped (counted in ``Take.dropped_tail_rows``,
``dropped_tail_bytes``). Any other bad run of rows (a bit flip, bytes deleted, duplicated or inserted) is
corruption: by default ``open_take`` raises ``TakeError`` naming the file, the row and its byte offset; the explicit
recovery call ``open_take(path, on_corrupt="skip")`` resynchronises on the rows' sync words and checksums, keeps
every intact row before and after the damage (in sequence order, duplicates once) with a warning, and lists the
sequence numbers lost in ``Take.skipped_rows``. Events follow the same rule: only a partial last line is torn.
"""

from __future__ import annotations

import json
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from armnet.names import name_problem
from armnet.takes.format import (
    ASCII_CODE,
    CHECKSUMS_SINCE,
    DEFAULT_CODES,
    END_FILE,
    EVENT_CHECK,
    EVENT_SEQ,
    EVENTS_FILE,
    FORMAT_ITEMS,
    HAS_EULER,
    HAS_POS,
    HAS_QUAT,
    HAS_STYLUS,
    HEADER_FILE,
    ITEM_COLUMNS,
    MAX_TORN_ROWS,
    RECORD_DTYPE,
    RECORDS_FILE,
    RECORDS_FILE_HEADER,
    RECORDS_MAGIC,
    RECORDS_VERSION,
    ROW_SYNC,
    SCHEMA,
    SCHEMA_VERSION,
    TAKE_SUFFIX,
    UNITS_TO_M,
    TakeError,
    TakeLabels,
    check_event,
    digest,
    dtype_descr,
    normalise_output_lists,
    row_crc_ok,
    verified,
)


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
    header = verified(header, hpath, required=version >= CHECKSUMS_SINCE)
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
        normalise_output_lists({int(k): v for k, v in lists.items()}, ())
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
    if "dtype" in records and records["dtype"] != dtype_descr():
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
    check_event(obj, epath, where + " is not a task event:")
    body = {k: v for k, v in obj.items() if k != EVENT_CHECK}
    if EVENT_CHECK in obj or version >= CHECKSUMS_SINCE:
        try:
            expected = digest(body)[7:23]
        except ValueError:
            expected = None
        if obj.get(EVENT_CHECK) != expected:
            raise TakeError(f"{epath}{where}: field {EVENT_CHECK!r} does not match (the line changed after it "
                            f"was written)")
        if body.get(EVENT_SEQ) != seq:
            raise TakeError(f"{epath}{where}: field {EVENT_SEQ!r} is {body.get(EVENT_SEQ)!r}, expected {seq} "
                            f"(a line is missing or repeated)")
    return {k: v for k, v in body.items() if k != EVENT_SEQ}


def _row_problems(raw: np.ndarray) -> np.ndarray:
    """Per aligned row: True if it is intact (sync word, CRC32, sequence number = its index)."""
    ok = row_crc_ok(raw)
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
        end = verified(_read_json(end_path, "end marker"), end_path, required=version >= CHECKSUMS_SINCE)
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
    if problem is None:  # every row up to the last good one is intact: those, copied once
        rows = raw[:last_good + 1].copy().view(RECORD_DTYPE).reshape(last_good + 1)
        return Take(path, header, rows, complete, dropped_tail_rows=torn or 0, dropped_tail_bytes=tail, end=end)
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
