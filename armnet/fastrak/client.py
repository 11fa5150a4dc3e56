"""FASTRAK host driver over pyserial: open, quiet, reset, status, station discovery, configuration, streaming.

Sequence (protocol notes 5.5, after VRPN, Vrui and VR Juggler): ``c`` + ``^Q`` and an input flush for a known
quiet state; optional ``^Y`` with its self-test wait; ``S`` to check the link; ``l1`` to find the active
stations; per station ``O`` (output list) and ``H`` (hemisphere); ``U``/``u``; ``F``/``f``; then ``C`` or ``P``.
8N1 with no hardware or software flow control (binary floats contain 0x11/0x13).
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field
from typing import Sequence

import serial

from .clock import WALL, Clock
from .codec import (
    CommandError,
    Readback,
    Record,
    StreamParser,
    SystemStatus,
    parse_active_stations,
    parse_error,
    parse_output_list,
    parse_status,
)

try:
    import termios
    _TTY_ERRORS: tuple[type[BaseException], ...] = (OSError, termios.error)
except ImportError:  # Windows: pyserial raises only SerialException / OSError there
    _TTY_ERRORS = (OSError,)

DEFAULT_ITEMS = (2, 11, 1)  # position, quaternion, CR LF: strong framing and an unambiguous rotation
COMMAND_GAP_S = 0.05        # VRPN leaves 50 ms between configuration commands
STREAMING_READBACKS = frozenset("E")  # while streaming only error records are expected besides data
RESET_WAIT_S = 10.0         # ^Y self-test of a real FASTRAK (InterSense units need about 20 s)


def with_stylus(items: Sequence[int]) -> tuple[int, ...]:
    """An output list that also reports the stylus switch (item 16, one 0/1 field): inserted before a trailing CR LF
    (item 1), else appended; unchanged if it has item 16 already."""
    items = tuple(int(i) for i in items)
    if 16 in items:
        return items
    return items[:-1] + (16, 1) if items and items[-1] == 1 else items + (16,)


class FastrakError(Exception):
    """The device did not answer as a FASTRAK should (no status record, command error)."""


class NoAnswer(FastrakError):
    """The device stayed silent where a readback was due (self-test, power off, wrong baud rate)."""


class PortLost(OSError):
    """A read, write or flush on the open port failed (EIO: an unplugged USB adapter, the pty's other end
    closed): the port is gone, which says nothing about the device."""


class ConfigError(ValueError):
    """A host-side configuration the device can never accept (e.g. an output list naming a quantity twice):
    reported at once, never retried as a device fault."""


def validate_config(*, items: Sequence[int] | None = DEFAULT_ITEMS, units: str = "inches", binary: bool = False,
                    hemisphere: Sequence[float] | None = None, stations: Sequence[int] | None = None,
                    stylus_stations: Sequence[int] = (), **_ignored) -> None:
    """Raise ConfigError if :meth:`FastrakClient.configure` could not apply these settings to any FASTRAK."""
    from .codec import Layout

    if units not in ("inches", "cm"):
        raise ConfigError(f"units must be 'inches' or 'cm', not {units!r}")
    for what, seq in (("stations", stations or ()), ("stylus stations", stylus_stations)):
        bad = [s for s in seq if isinstance(s, bool) or s not in (1, 2, 3, 4)]
        if bad:
            raise ConfigError(f"{what} must be among 1..4, got {list(seq)}")
    if stations is not None and not stations:
        raise ConfigError("stations: at least one station is needed")
    if hemisphere is not None:
        try:
            h = [float(v) for v in hemisphere]
        except (TypeError, ValueError):
            raise ConfigError(f"hemisphere {hemisphere!r}: expected three numbers") from None
        if len(h) != 3 or not all(abs(v) < 1e6 for v in h):
            raise ConfigError(f"hemisphere {hemisphere!r}: expected three finite numbers")
    if items is not None:
        try:
            lists = {tuple(int(i) for i in items)}
            if stylus_stations:
                lists.add(with_stylus(items))
            for lst in lists:
                if not lst:
                    raise ValueError("an output list needs at least one item")
                Layout(lst, bool(binary))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"output list {tuple(items)}: {exc}") from None


@dataclass
class DeviceSetup:
    """What the host configured (or found) on the device."""

    stations: list[int]
    items: dict[int, tuple[int, ...]]
    units: str
    binary: bool
    status: SystemStatus | None = None
    hemisphere: tuple[float, ...] | None = None
    errors: list[str] = field(default_factory=list)


class FastrakClient:
    """One open FASTRAK link. ``port`` is any pyserial URL or device path (``/dev/ttyUSB0``, ``/dev/pts/7``,
    ``rfc2217://host:port``...). Methods that wait take a timeout and raise FastrakError on silence; data
    records that arrive while waiting for a readback are kept for :meth:`read`."""

    def __init__(self, port: str, baud: int = 115200, *, read_timeout_s: float = 0.02,
                 command_gap_s: float = COMMAND_GAP_S, stop: threading.Event | None = None,
                 clock: Clock | None = None) -> None:
        self.port = port
        self.command_gap_s = command_gap_s
        self._stop = stop  # when set, waits (command gaps, the ^Y self-test) end at once so a closing reader exits
        self.serial = serial.serial_for_url(port, baudrate=baud, bytesize=8, parity="N", stopbits=1,
                                            timeout=read_timeout_s, xonxoff=False, rtscts=False, dsrdtr=False)
        #: what waits, timeouts and record stamps run on: ``clock``, else the port's own (an in-process
        #: ``fastrak://`` device's DeviceClock), else the wall clock
        self.clock: Clock = clock if clock is not None else getattr(self.serial, "clock", None) or WALL
        self.parser = StreamParser(readback_kinds=STREAMING_READBACKS)
        self._pending: list[Record | Readback] = []
        self.errors: list[str] = []  # command errors the device reported for commands nobody waited on
        self.units = "inches"
        self.stations: list[int] = []

    # --- raw I/O ----------------------------------------------------------------------------------------------
    def send(self, command: str | bytes, gap_s: float | None = None) -> None:
        """Send one command; a multi-character command gets its CR. Waits ``gap_s`` (default: command gap)."""
        data = command.encode("ascii") if isinstance(command, str) else command
        if len(data) > 1 and not data.endswith(b"\r"):
            data += b"\r"
        self._write(data)
        self._sleep(self.command_gap_s if gap_s is None else gap_s)

    def _write(self, data: bytes) -> None:
        try:
            self.serial.write(data)
            self.serial.flush()
        except (serial.SerialException, *_TTY_ERRORS) as exc:
            raise PortLost(f"writing to {self.port} failed: {exc}") from None

    def port_replaced(self) -> bool:
        """True if the configured path no longer names the device this link has open (a local path that
        vanished, or a link now pointing at another device, e.g. a replugged adapter or a new pty)."""
        if "://" in self.port:
            return False
        try:
            now, mine = os.stat(self.port), os.fstat(self.serial.fileno())
        except (OSError, AttributeError, ValueError, serial.SerialException):
            return True
        return (now.st_rdev, now.st_ino, now.st_dev) != (mine.st_rdev, mine.st_ino, mine.st_dev)

    def _sleep(self, seconds: float) -> None:
        self.clock.sleep(seconds, self._stop)

    def read(self, max_wait_s: float | None = None) -> list[Record | Readback]:
        """Records and readbacks that are complete now (waiting up to the read timeout for the first bytes).

        Each is stamped with the host time its last byte was read. Raises PortLost if the port is gone
        (unplugged, device closed)."""
        out, self._pending = self._pending, []
        try:
            if max_wait_s is not None:
                self.serial.timeout = max_wait_s
            data = self.serial.read(max(1, self.serial.in_waiting))
        except (serial.SerialException, *_TTY_ERRORS) as exc:
            self._pending = out  # what was complete before the failure is still handed out
            raise PortLost(f"reading from {self.port} failed: {exc}") from None
        now = self.clock.time()
        out += self.parser.feed(data, now) if data else self.parser.flush_idle()
        return out

    def take_pending(self) -> list[Record | Readback]:
        """Records received but not yet handed out (e.g. while waiting for a readback); clears them."""
        out, self._pending = self._pending, []
        return out

    def read_records(self, timeout_s: float) -> list[Record]:
        """Data records arriving within ``timeout_s`` (readbacks are dropped)."""
        end = self.clock.monotonic() + timeout_s
        out: list[Record] = []
        while self.clock.monotonic() < end:
            out += [r for r in self.read() if isinstance(r, Record)]
        return out

    def wait_readback(self, kind: str, timeout_s: float = 1.0, command: str | None = None) -> Readback:
        """The next readback of ``kind``; data records that come meanwhile are kept for :meth:`read`.

        An error record raises FastrakError if it answers ``command`` (or any, when ``command`` is None);
        errors for earlier commands are noted in :attr:`errors` and the wait goes on."""
        end = self.clock.monotonic() + timeout_s
        kept: list[Record | Readback] = []
        self.parser.readback_kinds = frozenset((kind, "E"))
        try:
            while self.clock.monotonic() < end:
                items = self.read()
                for i, item in enumerate(items):
                    if isinstance(item, Readback) and item.kind == "E":
                        text = _describe_error(item)
                        if command is None or _error_command(item) == command:
                            kept += items[i + 1:]  # what came after it is kept too
                            raise FastrakError(f"device rejected a command: {text}")
                        self.errors.append(text)
                    elif isinstance(item, Readback) and item.kind == kind:
                        kept += items[i + 1:]
                        return item
                    else:
                        kept.append(item)
        finally:
            self._pending = kept + self._pending
            self.parser.readback_kinds = STREAMING_READBACKS
        raise NoAnswer(f"no '{kind}' record from {self.port} within {timeout_s:.1f} s")

    def query(self, command: str, kind: str, timeout_s: float = 1.0) -> Readback:
        self.send(command, gap_s=0.0)
        return self.wait_readback(kind, timeout_s, command=command)

    # --- device operations ------------------------------------------------------------------------------------
    def quiet(self, settle_s: float = 0.1) -> None:
        """Known quiet state without a reset: stop continuous output, resume if suspended, drop what came."""
        self.send(b"c", gap_s=0.0)
        self.send(b"\x11", gap_s=settle_s)
        self._flush_input()
        self.parser.reset()
        self._pending.clear()

    def _flush_input(self) -> None:
        try:
            self.serial.reset_input_buffer()
        except (serial.SerialException, *_TTY_ERRORS) as exc:  # e.g. a pty whose other end hung up
            raise PortLost(f"flushing {self.port} failed: {exc}") from None

    def break_query(self) -> None:
        """A lone CR ends any half-sent command (VRPN's first escalation step)."""
        self.send(b"\r")

    def reset(self, wait_s: float = RESET_WAIT_S) -> None:
        """``^Y``: re-initialise as at power-up, then wait out the self-test without sending anything. The wait
        keeps reading (and discarding) so a port that vanishes meanwhile raises PortLost at once."""
        self.send(b"\x19", gap_s=0.0)
        end = self.clock.monotonic() + wait_s
        while self.clock.monotonic() < end and not (self._stop is not None and self._stop.is_set()):
            try:
                self.serial.timeout = min(0.05, max(0.001, end - self.clock.monotonic()))
                self.serial.read(max(1, self.serial.in_waiting))
            except (serial.SerialException, *_TTY_ERRORS) as exc:
                raise PortLost(f"{self.port} vanished during the ^Y self-test wait: {exc}") from None
            if self.port_replaced():
                raise PortLost(f"{self.port} was replaced during the ^Y self-test wait")
        self._flush_input()
        self.parser.reset()
        self._pending.clear()

    def status(self, timeout_s: float = 1.0) -> SystemStatus:
        """``S`` -> the system status; checks the link is a FASTRAK answering."""
        st = parse_status(self.query("S", "S", timeout_s))
        self.units = st.units
        self.parser.set_binary(st.binary)
        return st

    def active_stations(self, timeout_s: float = 1.0) -> list[int]:
        """``l1`` -> stations switched on (physically connected at power-up unless changed with ``l``)."""
        self.stations = parse_active_stations(self.query("l1", "l", timeout_s))
        return self.stations

    def set_active(self, station: int, on: bool) -> None:
        self.send(f"l{station},{int(on)}")

    def output_list(self, station: int, timeout_s: float = 1.0) -> tuple[int, ...]:
        items = parse_output_list(self.query(f"O{station}", "O", timeout_s))
        self.parser.set_layout(station, items)
        return items

    def set_output_list(self, station: int, items: Sequence[int]) -> None:
        self.parser.set_layout(station, items)  # validates the list before anything is sent
        self.send(f"O{station}," + ",".join(str(int(i)) for i in items))

    def set_hemisphere(self, station: int, vector: Sequence[float]) -> None:
        """Hemisphere zenith vector, e.g. (0, 0, 1) for a transmitter above the subject; (0, 0, 0) tracks."""
        self.send(f"H{station}," + ",".join(f"{float(v):g}" for v in vector))

    def set_units(self, units: str) -> None:
        if units not in ("inches", "cm"):
            raise ValueError(f"units must be 'inches' or 'cm', not {units!r}")
        self.send("U" if units == "inches" else "u")
        self.units = units

    def set_binary(self, binary: bool) -> None:
        self.send("f" if binary else "F")
        self.parser.set_binary(binary)

    def start_continuous(self) -> None:
        self.send(b"C", gap_s=0.0)

    def stop_continuous(self) -> None:
        self.send(b"c", gap_s=0.0)

    def poll(self) -> None:
        """``P``: one record per active station comes back."""
        try:
            self.serial.write(b"P")
        except (serial.SerialException, *_TTY_ERRORS) as exc:
            raise PortLost(f"writing to {self.port} failed: {exc}") from None

    def configure(self, *, items: Sequence[int] | None = DEFAULT_ITEMS, units: str = "inches",
                  binary: bool = False, hemisphere: Sequence[float] | None = None,
                  stations: Sequence[int] | None = None, reset_wait_s: float | None = None,
                  stylus_mouse_mode: bool = True, stylus_stations: Sequence[int] = ()) -> DeviceSetup:
        """The whole init: quiet (or ^Y and wait), status check, station discovery, per-station output list
        (``items=None`` keeps and reads back the device's lists) and hemisphere, units, ASCII/binary.
        ``stylus_stations``: active stations whose list also gets item 16, the stylus switch (see
        :func:`with_stylus`); ignored with ``items=None``. Raises ConfigError before sending anything if the
        settings cannot be applied to any FASTRAK."""
        validate_config(items=items, units=units, binary=binary, hemisphere=hemisphere, stations=stations,
                        stylus_stations=stylus_stations)
        if reset_wait_s is not None:
            self.reset(reset_wait_s)
        self.quiet()
        self.send("F")  # readbacks are ASCII anyway; start from a known format
        self.parser.set_binary(False)
        st = self.status()
        active = self.active_stations()
        if stations is not None:
            for s in range(1, 5):
                want = s in stations
                if want != (s in active):
                    self.set_active(s, want)
            active = self.active_stations()
            if set(active) != set(stations):
                raise FastrakError(f"asked for stations {sorted(stations)}, device has {active} active")
        if not active:
            raise FastrakError("the device reports no active stations (no receiver connected?)")
        lists: dict[int, tuple[int, ...]] = {}
        for s in active:
            if items is None:
                lists[s] = self.output_list(s)
            else:
                wanted = with_stylus(items) if s in stylus_stations else tuple(items)
                self.set_output_list(s, wanted)
                lists[s] = wanted
            if hemisphere is not None:
                self.set_hemisphere(s, hemisphere)
            self.send(f"I{s},0")  # no increment filter: every cycle reports every station, so frames complete
        if stylus_mouse_mode:
            self.send("e1,0")  # a stylus press is only reported (item 16); it neither polls nor pauses output
        self.set_units(units)
        self.set_binary(binary)
        return DeviceSetup(active, lists, units, binary, st, None if hemisphere is None else tuple(hemisphere),
                           list(self.errors))

    def close(self) -> None:
        """Stop continuous output (best effort) and close the port."""
        try:
            if self.serial.is_open:
                self.serial.write(b"c")
                self.serial.flush()
        except (serial.SerialException, OSError):
            pass
        finally:
            try:
                self.serial.close()
            except (serial.SerialException, OSError):
                pass

    def __enter__(self) -> "FastrakClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _error_command(rb: Readback) -> str | None:
    try:
        return parse_error(rb).command
    except ValueError:
        return None


def _describe_error(rb: Readback) -> str:
    try:
        err: CommandError = parse_error(rb)
        return f"{err.command!r} error code {err.code}"
    except ValueError:
        return rb.text
