"""A FASTRAK as a pure device model: no threads, no I/O, time passed in by its transport.

The model holds the real command set with the device's defaults and readback formats (manual OPM00PI002-G;
project protocol notes sections 2-3 and 7), the output lists, units and formats, the measurement cycle
(continuous output of one station per 8.33 ms cycle, 120 Hz / active stations; ``P`` polling; ASCII or binary;
whole records discarded when the simulated baud rate cannot carry them, manual E-2) and the faults
(:mod:`armnet.fastrak.faults`, on schedule or by :meth:`FastrakDevice.inject`). Decisions on unconfirmed points
are noted inline as ``[U]``.

A transport carries the bytes: :mod:`armnet.fastrak.transports.pty` (a pseudo-terminal that third-party hosts
open, on the wall clock) or :mod:`armnet.fastrak.transports.url` (pyserial's ``fastrak://`` URL, in process, on a
:class:`~armnet.fastrak.clock.DeviceClock`). Both call :meth:`receive` with the host's bytes, :meth:`advance`
with the time, and send what :meth:`take_output` returns, so the bytes are the same on either.
"""

from __future__ import annotations

import collections
import copy
import queue
import random
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from armnet.poses import SensorTrack
from armnet.rotations import euler_deg_from_matrix, matrix_from_euler_deg, quaternion_from_matrix

from .codec import SUPPORTED_ITEMS, Layout, encode_readback
from .device_config import (
    FILTER_MACROS,
    VERSION,
    CommandError,
    DeviceConfig,
    StationConfig,
    alignment_matrix,
    merge,
    parse_numbers,
)
from .faults import Fault
from .sensor_poses import track_to_record_values

CYCLE_HZ = 120.0
CYCLE_S = 1.0 / CYCLE_HZ
#: the command set (manual pp.41-90): letter -> how it is framed. "single": acts on the byte; "station": buffered
#: to CR, first field a station; "global": buffered to CR, no station. Control bytes are CONTROL_COMMANDS.
COMMANDS: dict[str, str] = {
    **dict.fromkeys("CcDdFfPSUuW", "single"),
    **dict.fromkeys("ABbeGHIlNOQRrV", "station"),
    **dict.fromkeys("ovTXxy", "global"),
}
CONTROL_COMMANDS = {0x0B: "save", 0x11: "resume", 0x13: "suspend", 0x19: "reinit"}
SINGLE_CHAR_COMMANDS = frozenset(ord(c) for c, kind in COMMANDS.items() if kind == "single")
BUFFERED_COMMANDS = frozenset(ord(c) for c, kind in COMMANDS.items() if kind != "single")
#: station settings read back and set alike: letter -> (StationConfig field, number of values, readback format per
#: value, lengths in the current units (True) or angles/plain numbers)
STATION_SETTINGS: dict[str, tuple[str, int, str, bool]] = {
    "A": ("alignment", 9, "%7.2f", True),
    "G": ("boresight_ref", 3, "%7.2f", False),
    "I": ("increment", 1, "%7.2f", True),
    "N": ("tip_offset", 3, "%7.3f", True),
    "Q": ("angular_envelope", 6, "%8.3f ", False),
    "V": ("position_envelope", 6, "%8.3f", True),
    "r": ("mounting", 3, "%8.3f", False),
}
MAX_COMMAND_LEN = 254
OUT_BUFFER_CAP = 8192  # bytes waiting for the host; beyond this new records are lost, as on a real line
MAX_CATCH_UP_S = 1.0   # a transport that fell further behind than this skips those cycles (the device missed them)


@dataclass
class EmulatorStats:
    cycles: int = 0
    records_sent: int = 0
    skipped_for_baud: int = 0   # solutions discarded because the line was still busy (manual E-2)
    lost_unread: int = 0        # records dropped because the host was not reading
    commands: int = 0
    errors: int = 0
    reconnects: int = 0


class FastrakDevice:
    """A FASTRAK whose receivers follow ``track`` (each station's ground-truth pose over time, looped when
    ``loop``). All times are seconds on the transport's clock; the device powers on at :meth:`power_on`.

    ``connected``: receivers plugged in (default: the track's stations); ``baud``: the line rate whose
    throughput limits output; ``busy_s``: the ``^Y`` / power-up self-test time (10 s real, small in tests);
    ``binary``/``centimetres``: the output format and units at power-up."""

    def __init__(self, track: SensorTrack, *, connected: Iterable[int] | None = None, baud: int = 115200,
                 busy_s: float = 10.0, faults: Sequence[Fault] = (), loop: bool = True, seed: int = 0,
                 power_on_busy: bool = False, binary: bool = False, centimetres: bool = False) -> None:
        self.track = track
        self.connected = set(connected if connected is not None else track.stations)
        if not self.connected or not self.connected <= {1, 2, 3, 4}:
            raise ValueError(f"connected receivers must be among 1..4, got {sorted(self.connected)}")
        missing = self.connected - set(track.stations)
        if missing:
            raise ValueError(f"the motion has no poses for station(s) {sorted(missing)}")
        self.baud = baud
        self.busy_s = busy_s
        self.loop = loop
        self.stats = EmulatorStats()
        #: (device time, station, bytes, intact) of every data record put on the line, newest last
        self.sent_log: collections.deque[tuple[float, int, bytes, bool]] = collections.deque(maxlen=200_000)
        self._faults = sorted(faults, key=lambda f: f.at_s)
        self._rng = random.Random(seed)
        self._inches = {s: v for s, v in track_to_record_values(track, "inches").items() if s in self.connected}
        self._rot = {s: np.asarray(track.stations[s].rot, float) for s in self.connected}
        self._last_output: dict[int, np.ndarray] = {}
        self._t = np.asarray(track.t, float)
        self._duration = float(self._t[-1] - self._t[0]) + (float(self._t[1] - self._t[0]) if len(self._t) > 1 else 0.0)
        self._layouts: dict[tuple, Layout] = {}
        self._injected: queue.Queue[Fault] = queue.Queue()
        # device state
        self.factory = DeviceConfig()
        self.factory.binary, self.factory.centimetres = binary, centimetres
        for s, sc in self.factory.stations.items():
            sc.active = s in self.connected
        self.saved = copy.deepcopy(self.factory)
        self.cfg = copy.deepcopy(self.saved)
        self.continuous = False
        self.suspended = False
        self._present = set(self.connected)      # receivers currently responding
        self._busy_until = 0.0
        self._power_on_busy = power_on_busy
        self.unplugged_until: float | None = None  # the cable is out until then (a "cable" fault)
        self._status_until = {"x": 0.0, "y": 0.0}
        self._truncate_next = False
        self._out = bytearray()
        self._cmd = bytearray()
        self._line_free_at = 0.0
        self._cycle_index = 0
        self._next_station: int | None = None  # the station the line owes a record next (fair order, see _cycle)
        self._t0 = 0.0
        self._now = 0.0
        self._next_cycle = 0.0
        self._stylus_down = False
        self._stylus_held = 0
        self._stylus_paused = False

    # --- time and bytes (the transport's side) ---------------------------------------------------------------
    def power_on(self, now: float) -> None:
        """Switch on at time ``now`` (the origin of fault times and of the motion)."""
        self._t0 = self._now = self._next_cycle = now
        if self._power_on_busy:
            self._busy_until = now + self.busy_s

    @property
    def elapsed_s(self) -> float:
        """Seconds since power-on, on the transport's clock (the last time it passed in)."""
        return self._now - self._t0

    @property
    def next_cycle_at(self) -> float:
        return self._next_cycle

    def inject(self, kind: str, arg: float | None = None) -> None:
        """Inject a fault now (thread-safe)."""
        self._injected.put(Fault(kind, 0.0, arg))

    def plugged(self, now: float) -> bool:
        """False while a pulled cable is out; the transport then carries nothing."""
        if self.unplugged_until is not None and now >= self.unplugged_until:
            self.unplugged_until = None
            self.stats.reconnects += 1
        return self.unplugged_until is None

    def advance(self, now: float) -> None:
        """Run the device up to time ``now``: due faults, then every 8.33 ms cycle that has come."""
        self._now = max(self._now, now)
        self._apply_due_faults(self._now)
        if self._now - self._next_cycle > MAX_CATCH_UP_S:  # the transport stalled: those cycles were missed
            self._next_cycle = self._now
        while self._now >= self._next_cycle:
            self._cycle(self._next_cycle)
            self._next_cycle += CYCLE_S

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host at time ``now`` (the device runs up to then first)."""
        self.advance(now)
        self._handle_input(data, self._now)

    def take_output(self, max_bytes: int | None = None) -> bytes:
        """Bytes waiting for the host (all, or at most ``max_bytes``), removed from the device's buffer."""
        n = len(self._out) if max_bytes is None else min(max_bytes, len(self._out))
        data = bytes(self._out[:n])
        del self._out[:n]
        return data

    def unsend(self, data: bytes) -> None:
        """Put bytes a transport could not deliver back at the front of the buffer."""
        self._out[:0] = data

    @property
    def output_waiting(self) -> int:
        return len(self._out)

    def _send(self, data: bytes) -> bool:
        if self.unplugged_until is not None:
            return False  # cable pulled: output goes nowhere
        if len(self._out) + len(data) > OUT_BUFFER_CAP:
            self.stats.lost_unread += 1
            return False
        self._out += data
        return True

    def _busy(self, now: float) -> bool:
        if self._busy_until and now >= self._busy_until:
            self._finish_reinit()
        return now < self._busy_until

    # --- output -----------------------------------------------------------------------------------------------
    def _active(self) -> list[int]:
        return [s for s, sc in self.cfg.stations.items() if sc.active]

    def _cycle(self, t: float) -> None:
        """One 8.33 ms solution cycle: solve the next active station (in station order) and send it if the line
        is free and it is the station the line owes a record.

        Fair order at any baud (manual E-2: "if the interface just missed a given receiver in the list ... the
        tracker will output nothing until this receiver is again processed"): a station whose solution found
        the line busy is owed; later cycles solve the other stations but send nothing until the owed station is
        solved again with the line free. So records always come in station order 1, 2, ..., N, 1, 2, ... and,
        when the line cannot carry 120 records/s, every station keeps coming at the same reduced rate (within
        one record). [U] unconfirmed on real hardware: the notes imply this rule, no capture at a low baud shows it."""
        self.stats.cycles += 1
        if self._busy(t):
            return
        self._stylus(t)
        if not self.continuous or self.suspended or self._stylus_paused:
            return
        active = self._active()
        if not active:
            return
        station = active[self._cycle_index % len(active)]
        self._cycle_index += 1
        if self._next_station not in active:
            self._next_station = station
        if station != self._next_station:
            self.stats.skipped_for_baud += 1  # owed to another station: this solution is discarded
            return
        if t < self._line_free_at:
            self.stats.skipped_for_baud += 1
            return
        self._emit(station, t)
        self._next_station = active[(active.index(station) + 1) % len(active)]

    def _emit(self, station: int, t: float) -> None:
        if station not in self._present:
            return  # receiver not responding: nothing for its slot
        data = self._record(station, t)
        if data is None:
            return
        intact = not self._truncate_next
        if self._truncate_next:
            self._truncate_next = False
            data = data[:self._rng.randrange(1, len(data))]
        self._line_free_at = max(t, self._line_free_at) + len(data) * 10.0 / self.baud
        if self._send(data):
            self.sent_log.append((t, station, data, intact))
            self.stats.records_sent += 1

    def _stylus(self, t: float) -> None:
        """Button mode 1 (the default, station 1 only, manual p.45, p.90): in polled mode a press acts as ``P``
        and, held down, repeats every 40 cycles (about 3 Hz); in continuous mode a press toggles output."""
        if 1 not in self.track.buttons or 1 not in self._present or not self.cfg.stations[1].active:
            return
        down = self._inches[1][16][self._sample_index(t)][0] > 0.5
        if self.cfg.button_mode != 1:
            self._stylus_down = down
            return
        if down and not self._stylus_down:
            self._stylus_held = 0
            if self.continuous:
                self._stylus_paused = not self._stylus_paused
            else:
                self._poll(t)
        elif down and not self.continuous:
            self._stylus_held += 1
            if self._stylus_held % 40 == 0:
                self._poll(t)
        self._stylus_down = down

    def _poll(self, now: float) -> None:
        """``P``: one record per active station, in station order, at once."""
        for s in self._active():
            self._emit(s, now)

    def _sample_index(self, t: float) -> int:
        mt = t - self._t0
        if self.loop and self._duration > 0:
            mt %= self._duration
        return self.track.index_at(self._t[0] + mt)

    def _record(self, station: int, t: float) -> bytes | None:
        """The station's record at time ``t``; None when ``I`` (increment) says it has not moved enough."""
        sc = self.cfg.stations[station]
        i = self._sample_index(t)
        pos, rot = self._device_pose(station, sc, i)
        last = self._last_output.get(station)
        if sc.increment > 0 and last is not None and float(np.linalg.norm(pos - last)) < sc.increment:
            return None  # [U] applied in polled and continuous mode alike
        self._last_output[station] = pos
        scale = 2.54 if self.cfg.centimetres else 1.0
        values: dict[int, Sequence[float]]
        if sc.modified():
            euler = euler_deg_from_matrix(rot)
            values = {4: tuple(euler.tolist()), 11: tuple(quaternion_from_matrix(rot).tolist())}
            values.update({c: tuple(rot[c - 5].tolist()) for c in (5, 6, 7)})
        else:  # the common case: exactly the values precomputed from the track
            v = self._inches[station]
            euler = v[4][i]
            values = {c: tuple(v[c][i].tolist()) for c in (4, 5, 6, 7, 11)}
        values[2] = tuple((pos * scale).tolist())
        values[3] = (0.0, 0.0, 0.0)  # [U] relative motion: reported as zero
        values[16] = (float(self._inches[station][16][i][0]),)
        return self._layout(sc.items).encode(station, self._status(sc, pos, euler, t), values)

    def _device_pose(self, station: int, sc: StationConfig, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Position (inches) and attitude matrix as the device reports them: the true pose through the
        transmitter mounting frame (r), the stylus tip offset (N), the hemisphere, the alignment frame (A) and
        the boresight (B, G). [U] the order and the sign conventions of r and B are this emulator's choice."""
        pos = self._inches[station][2][i]
        rot = self._rot[station][i]
        if sc.mounting != (0.0, 0.0, 0.0):
            r = matrix_from_euler_deg(*sc.mounting)
            pos, rot = r @ pos, r @ rot
        if sc.tip_offset != (0.0, 0.0, 0.0):
            pos = pos + rot @ np.asarray(sc.tip_offset)
        if not sc.hemisphere_tracking and float(pos @ np.asarray(sc.hemisphere)) < 0:
            pos = -pos  # the device cannot tell hemispheres apart (manual p.51): it reports the mirror image
        if sc.alignment != StationConfig.alignment:
            a = alignment_matrix(sc.alignment)
            pos, rot = a.T @ (pos - np.asarray(sc.alignment[:3])), a.T @ rot
        if sc.boresight is not None:
            rot = matrix_from_euler_deg(*sc.boresight_ref) @ np.asarray(sc.boresight).reshape(3, 3).T @ rot
        return pos, rot

    def _status(self, sc: StationConfig, pos_inches: np.ndarray, euler: np.ndarray, t: float) -> str:
        if t < self._status_until["x"]:
            return "x"
        if t < self._status_until["y"]:
            return "y"
        hi, lo = np.array(sc.position_envelope[:3]), np.array(sc.position_envelope[3:])
        if np.any(pos_inches > hi) or np.any(pos_inches < lo):
            return "x"
        ahi, alo = np.array(sc.angular_envelope[:3]), np.array(sc.angular_envelope[3:])
        if np.any(euler > ahi) or np.any(euler < alo):
            return "y"
        return " "

    def _layout(self, items: tuple[int, ...]) -> Layout:
        key = (items, self.cfg.binary)
        if key not in self._layouts:
            self._layouts[key] = Layout(items, self.cfg.binary)
        return self._layouts[key]

    # --- input ------------------------------------------------------------------------------------------------
    def _handle_input(self, data: bytes, now: float) -> None:
        for b in data:
            if self._busy(now):
                continue  # [U] self-test: input ignored
            if b in CONTROL_COMMANDS:
                self._cmd.clear()
                self._control(CONTROL_COMMANDS[b], now)
            elif self._cmd:
                if b in (0x0D, 0x0A):
                    line = self._cmd.decode("latin-1")
                    self._cmd.clear()
                    self._run_buffered(line)
                elif len(self._cmd) >= MAX_COMMAND_LEN:
                    self._error(self._cmd.decode("latin-1"), -5, 0)
                    self._cmd.clear()
                else:
                    self._cmd.append(b)
            elif b in (0x0D, 0x0A, 0x20):
                continue  # a stray CR breaks out of nothing (VRPN sends one); LF after CR is ignored
            elif b in SINGLE_CHAR_COMMANDS:
                self.stats.commands += 1
                self._single(chr(b), now)
            elif b in BUFFERED_COMMANDS:
                self._cmd.append(b)
            else:
                self._error(chr(b) if 0x20 <= b < 0x7F else f"\\x{b:02x}", -99, 0)  # [U] non-FASTRAK letters

    def _control(self, what: str, now: float) -> None:
        self.stats.commands += 1
        if what == "save":
            self.saved = copy.deepcopy(self.cfg)
        elif what == "resume":
            self.suspended = False
        elif what == "suspend":
            self.suspended = True
        elif what == "reinit":
            self._start_reinit(now, self.busy_s)

    def _start_reinit(self, now: float, busy_s: float) -> None:
        self._busy_until = now + max(busy_s, 1e-6)
        self.continuous = False
        self.suspended = False
        self._out.clear()
        self._cmd.clear()

    def _finish_reinit(self) -> None:
        """End of the self-test: saved configuration back, active stations = receivers connected now."""
        self._busy_until = 0.0
        self.cfg = copy.deepcopy(self.saved)
        for s, sc in self.cfg.stations.items():
            sc.active = s in self._present
        self._line_free_at = 0.0

    def _single(self, c: str, now: float) -> None:
        cfg = self.cfg
        if c == "C":
            if not self.continuous:
                self._cycle_index = 0  # output starts with the first active station (manual p.90)
                self._next_station = None
            self.continuous = True
            self._stylus_paused = False
        elif c == "c":
            self.continuous = False
        elif c in "Dd":
            cfg.compensation = c == "D"
        elif c in "Ff":
            cfg.binary = c == "f"
        elif c in "Uu":
            cfg.centimetres = c == "u"
        elif c == "P":
            self._poll(now)  # [U] in continuous mode too: one extra cycle
        elif c == "S":
            self._send(self._status_record())
        elif c == "W":
            self.cfg = copy.deepcopy(self.factory)

    def _status_record(self) -> bytes:
        cfg = self.cfg
        flags = 0x3F0 | cfg.binary | cfg.centimetres << 1 | cfg.compensation << 2 | self.continuous << 3
        active = self._active()
        smap = sum(1 << (s - 1) for s in active)
        text = f"{flags:03X}   " + " F3" + f"{smap:X}" + "  " + f"{VERSION:<6}" + f"{cfg.system_id:<32.32}"
        return encode_readback("S", active[0] if active else 1, text)

    def _error(self, command: str, code: int, field_no: int, station: int = 1) -> None:
        self.stats.errors += 1
        text = f"*ERROR*{command}*ERROR* EC {code}*PS{field_no:<3d}*FL{field_no:<2d}*ST{station - 1}"
        self._send(encode_readback("E", None, text))

    def _run_buffered(self, line: str) -> None:
        self.stats.commands += 1
        letter, rest = line[0], line[1:]
        fields = rest.split(",") if rest else []
        try:
            if COMMANDS[letter] == "global":
                self._global_command(letter, rest, fields)
            else:
                self._station_command(letter, fields)
        except CommandError as err:
            st = fields[0].strip() if fields else "1"
            self._error(line, err.code, err.field_no, int(st) if st in ("1", "2", "3", "4") else 1)

    def _lengths(self, values: list[float | None]) -> list[float | None]:
        """Command lengths in the current units -> inches (how the emulator keeps them)."""
        k = 1 / 2.54 if self.cfg.centimetres else 1.0
        return [None if v is None else v * k for v in values]

    def _shown(self, inches: tuple[float, ...]) -> tuple[float, ...]:
        k = 2.54 if self.cfg.centimetres else 1.0
        return tuple(v * k for v in inches)

    def _station(self, fields: list[str]) -> int:
        if not fields or fields[0].strip() == "":
            raise CommandError(-1, 0)
        try:
            st = int(fields[0])
        except ValueError:
            raise CommandError(-2, 0) from None
        if not 1 <= st <= 4:
            raise CommandError(-3, 0)
        return st

    def _station_command(self, letter: str, fields: list[str]) -> None:
        st = self._station(fields)
        sc = self.cfg.stations[st]
        args = fields[1:]
        query = not any(a.strip() for a in args)  # "N1," (Vrui) asks as "N1" does
        if letter in STATION_SETTINGS:
            self._station_setting(letter, st, sc, args, query)
        elif letter == "O":
            if query:
                self._send(encode_readback("O", st, "".join(f"{i:2d}" for i in sc.items)))
                return
            try:
                items = tuple(int(a) for a in args if a.strip() != "")
            except ValueError:
                raise CommandError(-2, 1) from None
            if not items or any(i not in SUPPORTED_ITEMS for i in items):
                raise CommandError(-3, 1)
            try:
                Layout(items, False)
            except ValueError:
                raise CommandError(-3, 1) from None
            sc.items = items
        elif letter == "l":
            if query:
                self._send(encode_readback("l", st, "".join(
                    "1" if self.cfg.stations[s].active else "0" for s in range(1, 5))))
                return
            state = args[0].strip()
            if state not in ("0", "1"):
                raise CommandError(-3, 1)
            sc.active = state == "1"
        elif letter == "H":
            if query:
                self._send(encode_readback("H", st, "".join("%7.3f" % x for x in sc.hemisphere)))
                return
            h = merge(sc.hemisphere, parse_numbers(args, 3))
            if h == (0.0, 0.0, 0.0):
                sc.hemisphere_tracking = True
            else:
                sc.hemisphere, sc.hemisphere_tracking = h, False
        elif letter == "B":
            if st in self._present:  # the current attitude (after r, A) becomes the G angles from now on
                sc.boresight = None
                _, rot = self._device_pose(st, sc, self._sample_index(self._now))
                sc.boresight = tuple(rot.ravel().tolist())
        elif letter == "b":
            sc.boresight = None
        elif letter == "R":
            sc.alignment = StationConfig().alignment
        elif letter == "e":
            mode = parse_numbers(args, 1)[0]
            if mode not in (0.0, 1.0):
                raise CommandError(-3, 1)
            self.cfg.button_mode = int(mode)

    def _station_setting(self, letter: str, st: int, sc: StationConfig, args: list[str], query: bool) -> None:
        """A command of :data:`STATION_SETTINGS`: read back, or set (the given fields; empty ones kept)."""
        field, n, fmt, lengths = STATION_SETTINGS[letter]
        current = getattr(sc, field)
        values = (current,) if n == 1 else tuple(current)
        if query:
            shown = self._shown(values) if lengths else values
            self._send(encode_readback(letter, st, "".join(fmt % x for x in shown)))
            return
        given = parse_numbers(args, n)
        merged = merge(values, self._lengths(given) if lengths else given)
        if letter == "A":
            alignment_matrix(merged)  # refuses a degenerate frame
        setattr(sc, field, merged[0] if n == 1 else merged)
        if letter == "I":
            self._last_output.pop(st, None)  # the next record is reported whatever the increment

    def _global_command(self, letter: str, rest: str, fields: list[str]) -> None:
        cfg = self.cfg
        if letter in "vx":
            attr = "attitude_filter" if letter == "v" else "position_filter"
            if not rest:
                self._send(encode_readback(letter, None, "".join(" %6.3f" % x for x in getattr(cfg, attr))))
            elif "," not in rest:
                macro = parse_numbers([rest], 1)[0]
                if macro not in FILTER_MACROS:
                    raise CommandError(-3, 1)
                cfg.attitude_filter = cfg.position_filter = FILTER_MACROS[int(macro)]  # a macro sets both
            else:
                setattr(cfg, attr, merge(getattr(cfg, attr), parse_numbers(fields, 4)))
        elif letter == "X":
            if rest:
                cfg.system_id = rest[:32]
            else:
                self._send(encode_readback("X", None, f"{cfg.system_id:<32.32}"))
        elif letter == "y":
            if not rest:
                self._send(encode_readback("y", None, str(cfg.sync_mode)))
            elif rest.strip() in ("0", "1", "2"):
                cfg.sync_mode = int(rest)
            else:
                raise CommandError(-3, 1)
        elif letter == "T":
            self._send(encode_readback("T", None, "  0"))  # [U] no BIT errors to report
        elif letter == "o":
            rates = {"24": 2400, "48": 4800, "96": 9600, "192": 19200, "384": 38400, "576": 57600, "1152": 115200}
            if not fields or fields[0].strip() not in rates:
                raise CommandError(-3, 1)
            self.baud = rates[fields[0].strip()]

    # --- faults -----------------------------------------------------------------------------------------------
    def _apply_due_faults(self, now: float) -> None:
        while self._faults and now - self._t0 >= self._faults[0].at_s:
            self._apply_fault(self._faults.pop(0), now)
        while not self._injected.empty():
            self._apply_fault(self._injected.get_nowait(), now)

    def _apply_fault(self, f: Fault, now: float) -> None:
        if f.kind == "garbage":
            n = int(f.arg or 64)
            self._send(bytes(self._rng.randrange(256) for _ in range(n)))
        elif f.kind == "truncate":
            self._truncate_next = True
        elif f.kind == "dropout":
            station = int(f.arg) if f.arg else max(self._active() or [1])
            self._present.discard(station)
        elif f.kind == "cable":
            self._out.clear()  # the transport sees plugged() False and closes its end
            self.unplugged_until = now + (1.0 if f.arg is None else f.arg)
        elif f.kind in ("x", "y"):
            self._status_until[f.kind] = now + (1.0 if f.arg is None else f.arg)
        elif f.kind == "busy":
            self._start_reinit(now, self.busy_s if f.arg is None else f.arg)
