"""A background-thread FASTRAK reader that never blocks its consumer.

The thread owns the serial port: it connects and configures the device (:class:`FastrakClient`), streams
(continuous ``C``, or ``P`` polls at ``poll_hz``), parses, and publishes

- the latest complete frame (one record of every active station from one output cycle), and
- every record, stamped on arrival, in a queue for recorders.

A watchdog (as VRPN's 2 s serial watchdog) reports when no complete frame came for ``watchdog_s``. Faults of the
port (it will not open, a read or write fails: an unplugged adapter) are told apart from a silent device: the port
is reopened with a short backoff and nothing is reset (a device still streaming is taken as it is); a silent device
is probed with ``S`` until it answers, then configured again (``^Y`` only after ``silent_reset_s``); a device that
answers but whose frames stay incomplete gets escalating resets (a lone CR, then ``^Y`` and its self-test wait).
Host-side configuration errors raise ``ConfigError`` from the constructor. Records already received are never
discarded by a reconnect.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import asdict, dataclass
from typing import Sequence

import serial

from .client import (
    DEFAULT_ITEMS,
    RESET_WAIT_S,
    ConfigError,
    DeviceSetup,
    FastrakClient,
    NoAnswer,
    PortLost,
    validate_config,
)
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
    ``fastrak://`` device's clock, from the first connect; the wall clock before that).
    ``probe_s``: how long each ``S`` probe of a silent device waits; ``silent_reset_s``: silence before a ^Y;
    ``resume_s``: after a reopened port, how long to wait for the still-streaming device before configuring it."""

    def __init__(self, port: str, *, baud: int = 115200, mode: str = "continuous", poll_hz: float = 60.0,
                 items: Sequence[int] | None = DEFAULT_ITEMS, units: str = "inches", binary: bool = False,
                 hemisphere: Sequence[float] | None = None, stations: Sequence[int] | None = None,
                 stylus_stations: Sequence[int] = (), watchdog_s: float = 2.0, reset_wait_s: float = RESET_WAIT_S, reset_first: bool = False,
                 retry_delay_s: float = 0.5, command_gap_s: float = 0.05, start: bool = True,
                 clock: Clock | None = None, probe_s: float = 0.25, silent_reset_s: float = 15.0,
                 resume_s: float = 0.5) -> None:
        if mode not in ("continuous", "polled"):
            raise ValueError(f"mode must be 'continuous' or 'polled', not {mode!r}")
        if not 0 < poll_hz <= 1000:
            raise ConfigError(f"poll_hz must be in (0, 1000], got {poll_hz}")
        try:
            validate_config(items=items, units=units, binary=binary, hemisphere=hemisphere, stations=stations,
                            stylus_stations=stylus_stations)  # a host-side error is reported here, never retried
        except TypeError as exc:
            raise ConfigError(str(exc)) from None
        self.port, self.baud, self.mode, self.poll_hz = port, baud, mode, poll_hz
        self.config = ReaderConfig(
            items=None if items is None else tuple(int(i) for i in items), units=units, binary=binary,
            hemisphere=None if hemisphere is None else tuple(float(v) for v in hemisphere),
            stations=None if stations is None else tuple(int(s) for s in stations),
            stylus_stations=tuple(int(s) for s in stylus_stations))
        self._clock: Clock | None = clock
        self.watchdog_s, self.reset_wait_s, self.retry_delay_s = watchdog_s, reset_wait_s, retry_delay_s
        self.command_gap_s, self.probe_s, self.silent_reset_s = command_gap_s, probe_s, silent_reset_s
        self.resume_s = resume_s
        self.fatal_error: str | None = None  # set when the thread gave up on a host-side configuration error
        self._reset_first = reset_first
        self._records: collections.deque[Record] = collections.deque()
        #: set after a read that completed a frame (and at close): a consumer waits on it instead of polling
        #: (clear, then drain), woken once per frame, not per record; records of an incomplete frame wait there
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
        """Open, configure, stream; on a fault tell the port's failure from the device's:

        - the port will not open, or a read/write on it fails (PortLost: EIO, unplugged adapter): close it and
          reopen the configured path with a short backoff; the escalation level is untouched and nothing is
          sent to a port that is not there; a device still streaming with our setup is taken as it is;
        - the device is silent with the port open: probe it with ``S`` (cheap, harmless) until it answers, then
          configure again; only after ``silent_reset_s`` of silence a ``^Y``;
        - the device answers but frames do not complete (a receiver dropped out) or it rejects the setup:
          escalate (CR, then ``^Y`` and its self-test wait);
        - a host-side configuration error (ConfigError): reported once in :attr:`fatal_error`; the thread ends.
        """
        level = 2 if self._reset_first else 0
        first = True
        client: FastrakClient | None = None
        probe = False  # the device went silent: probe with S before configuring
        answered = False  # it answered the last probe: silence during the setup after it is misbehaviour
        opens_failed = 0
        while not self._stop.is_set():
            try:
                got_frame: bool | None = None
                frames_before = self._frames
                if client is None:
                    client = self._open()
                    opens_failed = 0
                    if self._setup is not None and self.mode == "continuous" and level == 0 and not probe:
                        got_frame = self._resume(client) or None  # a replugged cable: the device still streams
                if got_frame is None:
                    if probe:
                        self._probe(client)
                        probe, answered = False, True
                    self._configure(client, level)
                    answered = False
                    if not first:
                        with self._lock:
                            self._reconnects += 1
                    first = False
                    got_frame = self._stream(client)
                if self._stop.is_set():
                    break
                level = 0 if got_frame and self._frames > frames_before else min(level + 1, 2)
                probe = level < 2  # silence: a cheap re-sync first; incomplete frames twice: a reset
            except ConfigError as exc:
                self.fatal_error = f"{self.port}: {exc}"
                self._error(self.fatal_error + " (not retried: fix the settings)")
                break
            except (PortUnavailable, PortLost) as exc:
                stage = "connecting to" if isinstance(exc, PortUnavailable) else "link lost on"
                self._error(f"{stage} {self.port}: {exc} (reopening)")
                self._close(client)
                client = None
                probe = False
                opens_failed += 1
                backoff_s = min(self.retry_delay_s, 0.025 * 2 ** min(opens_failed, 2))  # 25, 50, then 100 ms
                self.clock.sleep(backoff_s, self._stop)
            except NoAnswer as exc:
                if answered:  # it answered S, then not the setup: reset harder on the next try
                    level = min(level + 1, 2)
                self._error(f"no answer from {self.port}: {exc} (probing)")
                probe, answered = True, False
            except Exception as exc:  # noqa: BLE001 - the thread must outlive any failure of port or device
                level = min(level + 1, 2)  # the device answered badly: reset harder
                probe = answered = False
                self._error(f"{self.port}: {exc} (retrying with {RESET_STEPS[level]})")
                self.clock.sleep(self.retry_delay_s, self._stop)
            finally:
                with self._lock:
                    self._connected = False
        self._close(client)

    def _close(self, client: FastrakClient | None) -> None:
        if client is None:
            return
        pending = [r for r in client.take_pending() if isinstance(r, Record)]
        if pending:
            self._keep(pending)
            self.records_ready.set()
        client.close()

    def _keep(self, records) -> None:
        for rec in records:
            if len(self._records) >= MAX_QUEUED_RECORDS:
                self._records.popleft()
                with self._lock:
                    self._dropped += 1
            self._records.append(rec)

    def _open(self) -> FastrakClient:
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
        return client

    def _probe(self, client: FastrakClient) -> None:
        """Until the device answers ``S`` (returns) or the port goes (PortLost): quiet, probe every
        ``probe_s``; one ``^Y`` after ``silent_reset_s`` of silence."""
        start = self.clock.monotonic()
        reset_sent = False
        client.quiet(settle_s=0.0)
        while not self._stop.is_set():
            if client.port_replaced():
                raise PortLost(f"{self.port} now names another device (replugged)")
            try:
                client.query("S", "S", timeout_s=self.probe_s)
                return
            except NoAnswer as exc:
                self._error(f"no answer from {self.port}: {exc} (probing)")
            if not reset_sent and self.clock.monotonic() - start >= self.silent_reset_s:
                self._error(f"{self.port} silent for {self.silent_reset_s:.0f} s; sending ^Y")
                client.reset(self.reset_wait_s)
                reset_sent = True

    def _resume(self, client: FastrakClient) -> bool:
        """After reopening a lost port: if the device is still streaming with the setup it had (a pulled cable
        leaves it running), take its records without configuring again; False if no complete frame comes
        within ``resume_s``."""
        setup = self._setup
        assert setup is not None  # only called once a setup is known
        client.parser.set_binary(setup.binary)
        for station, items in setup.items.items():
            client.parser.set_layout(station, items)
        return self._stream(client, first_frame_s=self.resume_s, count_reconnect=True)

    def _configure(self, client: FastrakClient, level: int) -> None:
        if level >= 1:
            client.break_query()
        self._setup = client.configure(**asdict(self.config), reset_wait_s=self.reset_wait_s if level >= 2 else None)
        if self.mode == "continuous":
            client.start_continuous()
        with self._lock:
            self._connected = True

    def _stream(self, client: FastrakClient, first_frame_s: float | None = None,
                count_reconnect: bool = False) -> bool:
        """Read until stopped or the watchdog fires (after ``first_frame_s`` for the first frame, if given);
        True if at least one complete frame came. ``count_reconnect``: the first frame counts as a reconnect."""
        assert self._setup is not None  # set by _configure (or kept from it for _resume)
        stations = tuple(self._setup.stations)
        frames = FrameAssembler(stations)
        got_frame = completed = False
        last_frame_at = self.clock.monotonic()
        if first_frame_s is not None:
            last_frame_at += first_frame_s - self.watchdog_s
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
                self._keep((rec,))
                frame = frames.add(rec)
                if frame is not None:
                    self._latest = frame
                    got_frame = completed = True
                    last_frame_at = self.clock.monotonic()
                    with self._lock:
                        self._connected = True
                        self._frames += 1
                        if count_reconnect:
                            self._reconnects += 1
                            count_reconnect = False
                        self._frame_times.append(last_frame_at)
            if completed:
                self.records_ready.set()  # once per read that completed a frame: the consumer takes it at once
                completed = False
            counts = parser.counts
            with self._lock:
                self._record_count += sum(isinstance(r, Record) for r in items)
                self._damaged += counts.damaged + counts.skipped_bytes - seen[0] - seen[1]
            seen = (counts.damaged, counts.skipped_bytes)
            if self.clock.monotonic() - last_frame_at > self.watchdog_s:
                if first_frame_s is not None and not got_frame:
                    return False  # quietly: the caller configures the device now
                missing = sorted(set(stations) - set(frames.partial)) if frames.partial else list(stations)
                self._error(f"no complete frame from {self.port} for {self.watchdog_s:.1f} s (no records from "
                            f"station(s) {missing}); reconnecting")
                return got_frame
        return got_frame
