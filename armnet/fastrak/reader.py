"""A background-thread FASTRAK reader that never blocks its consumer.

The thread owns the serial port: it connects and configures the device (:class:`FastrakClient`), streams
(continuous ``C``, or ``P`` polls at ``poll_hz``), parses, and publishes

- the latest complete frame (one record of every active station from one output cycle), and
- every record, stamped on arrival, in a queue for recorders.

A watchdog (as VRPN's 2 s serial watchdog) reports when no complete frame came for ``watchdog_s`` and
reconnects with escalating resets: reopen + ``c``; then a lone CR first; then ``^Y`` and its self-test wait.
The escalation level drops back to zero after the next complete frame. Records already received are never
discarded by a reconnect.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import asdict, dataclass
from typing import Sequence

import serial

from .client import DEFAULT_ITEMS, RESET_WAIT_S, DeviceSetup, FastrakClient
from .clock import WALL, Clock
from .codec import Record
from .frames import FrameAssembler

RESET_STEPS = ("c and a flush", "a lone CR, c and a flush", "^Y and its self-test wait")  # by escalation level
MAX_QUEUED_RECORDS = 1_000_000  # about 2.3 h at 120 records/s; older records are dropped (and counted) beyond


@dataclass(frozen=True)
class ReaderConfig:
    """What the reader sends to the device at every (re)connect (see :meth:`FastrakClient.configure`)."""

    items: tuple[int, ...] | None = DEFAULT_ITEMS
    units: str = "inches"
    binary: bool = False
    hemisphere: tuple[float, ...] | None = None
    stations: tuple[int, ...] | None = None
    stylus_stations: tuple[int, ...] = ()


class PortUnavailable(OSError):
    """The port could not be opened (missing, unplugged adapter, in use): no device was reached."""


@dataclass(frozen=True)
class ReaderStats:
    """A snapshot: ``rate_hz`` complete frames per second (last 2 s), record and fault counters."""

    connected: bool
    rate_hz: float
    frames: int
    records: int
    damaged: int       # damaged record candidates plus bytes that belonged to no record
    dropped: int       # records dropped from a full queue (nobody draining it)
    reconnects: int
    stations: tuple[int, ...]
    units: str
    last_error: str             # the most recent problem, kept after recovery (see last_error_age_s)
    last_error_age_s: float = float("inf")  # seconds since last_error was set


class FastrakReader:
    """Reads a FASTRAK (or the emulator) on a background thread. Consumer calls never block:
    :meth:`latest_frame`, :meth:`drain_records`, :attr:`stats`, :meth:`close`.

    ``mode``: ``"continuous"`` or ``"polled"``. ``items``/``units``/``binary``/``hemisphere``/``stations`` are
    sent to the device at every (re)connect (see :meth:`FastrakClient.configure`); ``stylus_stations`` (e.g.
    ``(1,)``) also request item 16, the stylus switch, from those stations (``Record.values[16] == (0.0,)`` or
    ``(1.0,)``). ``reset_wait_s`` is the ^Y
    self-test wait used at the third escalation level (and at the first connect if ``reset_first``).
    ``clock``: what the thread waits on and stamps with (default: the port's own, e.g. an in-process
    ``fastrak://`` device's clock, from the first connect; the wall clock before that)."""

    def __init__(self, port: str, *, baud: int = 115200, mode: str = "continuous", poll_hz: float = 60.0,
                 items: Sequence[int] | None = DEFAULT_ITEMS, units: str = "inches", binary: bool = False,
                 hemisphere: Sequence[float] | None = None, stations: Sequence[int] | None = None,
                 stylus_stations: Sequence[int] = (), watchdog_s: float = 2.0, reset_wait_s: float = RESET_WAIT_S, reset_first: bool = False,
                 retry_delay_s: float = 0.5, command_gap_s: float = 0.05, start: bool = True,
                 clock: Clock | None = None) -> None:
        if mode not in ("continuous", "polled"):
            raise ValueError(f"mode must be 'continuous' or 'polled', not {mode!r}")
        self.port, self.baud, self.mode, self.poll_hz = port, baud, mode, poll_hz
        self.config = ReaderConfig(
            items=None if items is None else tuple(int(i) for i in items), units=units, binary=binary,
            hemisphere=None if hemisphere is None else tuple(float(v) for v in hemisphere),
            stations=None if stations is None else tuple(int(s) for s in stations),
            stylus_stations=tuple(int(s) for s in stylus_stations))
        self._clock: Clock | None = clock
        self.watchdog_s, self.reset_wait_s, self.retry_delay_s = watchdog_s, reset_wait_s, retry_delay_s
        self.command_gap_s = command_gap_s
        self._reset_first = reset_first
        self._records: collections.deque[Record] = collections.deque()
        #: set whenever records were queued: a consumer waits on it instead of polling (clear, then drain)
        self.records_ready = threading.Event()
        self._latest: dict[int, Record] | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()  # guards only the small counters below, never held across I/O
        self._connected = False
        self._frames = 0
        self._record_count = 0
        self._damaged = 0
        self._dropped = 0
        self._reconnects = 0
        self._last_error = ""
        self._last_error_at = float("-inf")
        self._setup: DeviceSetup | None = None
        self._frame_times: collections.deque[float] = collections.deque(maxlen=1024)
        self._thread = threading.Thread(target=self._run, name="fastrak-reader", daemon=True)
        if start:
            self._thread.start()

    # --- consumer side (never blocks) --------------------------------------------------------------------------
    def start(self) -> None:
        if not self._thread.is_alive():
            self._thread.start()

    def latest_frame(self) -> dict[int, Record] | None:
        """The newest complete frame (station -> Record), or None before the first one."""
        return self._latest

    def drain_records(self) -> list[Record]:
        """Every record received since the last call, in arrival order."""
        out = []
        popleft = self._records.popleft
        try:
            while True:
                out.append(popleft())
        except IndexError:
            return out

    @property
    def units(self) -> str:
        return self.config.units

    @property
    def setup(self) -> DeviceSetup | None:
        return self._setup

    @property
    def stats(self) -> ReaderStats:
        now = self.clock.monotonic()
        with self._lock:
            recent = [t for t in self._frame_times if now - t <= 2.0]
            rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 and recent[-1] > recent[0] else 0.0
            setup = self._setup
            return ReaderStats(self._connected, rate, self._frames, self._record_count, self._damaged,
                               self._dropped, self._reconnects, tuple(setup.stations) if setup else (),
                               self.units, self._last_error, now - self._last_error_at)

    def close(self, timeout_s: float = 3.0) -> None:
        """Stop the thread and close the port (waits at most ``timeout_s``)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def __enter__(self) -> "FastrakReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def clock(self) -> Clock:
        return self._clock if self._clock is not None else WALL

    # --- reader thread ----------------------------------------------------------------------------------------
    def _error(self, message: str) -> None:
        with self._lock:
            self._last_error = message
            self._last_error_at = self.clock.monotonic()

    def _run(self) -> None:
        level = 2 if self._reset_first else 0
        first = True
        while not self._stop.is_set():
            client = None
            frames_before = self._frames
            try:
                client = self._connect(level)
                if not first:
                    with self._lock:
                        self._reconnects += 1
                first = False
                got_frame = self._stream(client)
                level = 0 if got_frame else min(level + 1, 2)
            except Exception as exc:  # noqa: BLE001 - the thread must outlive any failure of port or device
                stage = "connecting to" if client is None else "link lost on"
                if self._frames > frames_before:
                    level = 0  # it worked until now: start gently
                elif not isinstance(exc, PortUnavailable):
                    level = min(level + 1, 2)  # the device answered badly or not at all: reset harder
                self._error(f"{stage} {self.port}: {exc} (retrying with {RESET_STEPS[level]})")
                self.clock.sleep(self.retry_delay_s, self._stop)
            finally:
                with self._lock:
                    self._connected = False
                if client is not None:
                    client.close()

    def _connect(self, level: int) -> FastrakClient:
        try:
            client = FastrakClient(self.port, self.baud, command_gap_s=self.command_gap_s, stop=self._stop,
                                   clock=self._clock)
        except (serial.SerialException, OSError) as exc:
            raise PortUnavailable(str(exc)) from None
        if self._clock is None:
            self._clock = client.clock  # from now on even retry waits run on the device's time
            with self._lock:
                if self._last_error:
                    self._last_error_at = self._clock.monotonic()
        try:
            if level >= 1:
                client.break_query()
            self._setup = client.configure(**asdict(self.config), reset_wait_s=self.reset_wait_s if level >= 2 else None)
            if self.mode == "continuous":
                client.start_continuous()
        except BaseException:
            client.close()
            raise
        with self._lock:
            self._connected = True
        return client

    def _stream(self, client: FastrakClient) -> bool:
        """Read until stopped or the watchdog fires; True if at least one complete frame came."""
        assert self._setup is not None  # set by _connect
        stations = tuple(self._setup.stations)
        frames = FrameAssembler(stations)
        got_frame = False
        last_frame_at = self.clock.monotonic()
        poll_period = 1.0 / self.poll_hz
        next_poll = self.clock.monotonic()
        parser = client.parser
        seen = (parser.counts.damaged, parser.counts.skipped_bytes)
        while not self._stop.is_set():
            now = self.clock.monotonic()
            if self.mode == "polled" and now >= next_poll:
                client.poll()
                next_poll = max(next_poll + poll_period, now)
            items = client.read(max_wait_s=min(0.02, poll_period) if self.mode == "polled" else 0.02)
            for rec in items:
                if not isinstance(rec, Record):
                    continue
                if len(self._records) >= MAX_QUEUED_RECORDS:
                    self._records.popleft()
                    with self._lock:
                        self._dropped += 1
                self._records.append(rec)
                frame = frames.add(rec)
                if frame is not None:
                    self._latest = frame
                    got_frame = True
                    last_frame_at = self.clock.monotonic()
                    with self._lock:
                        self._frames += 1
                        self._frame_times.append(last_frame_at)
            if items:
                self.records_ready.set()  # once per read: the consumer takes the whole read at once
            counts = parser.counts
            with self._lock:
                self._record_count += sum(isinstance(r, Record) for r in items)
                self._damaged += counts.damaged + counts.skipped_bytes - seen[0] - seen[1]
            seen = (counts.damaged, counts.skipped_bytes)
            if self.clock.monotonic() - last_frame_at > self.watchdog_s:
                missing = sorted(set(stations) - set(frames.partial)) if frames.partial else list(stations)
                self._error(f"no complete frame from {self.port} for {self.watchdog_s:.1f} s (no records from "
                            f"station(s) {missing}); reconnecting")
                return got_frame
        return got_frame
