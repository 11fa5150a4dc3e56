"""The in-process transport: an emulated FASTRAK behind pyserial's URL handlers, on any OS, without a pty.

``serial.serial_for_url("fastrak://?stations=4&motion=rot")`` (after ``import armnet.fastrak``, which registers
the handler in ``serial.protocol_handler_packages``) returns a :class:`FastrakSerial`: a pyserial port whose
other end is a :class:`~armnet.fastrak.device_model.FastrakDevice`, so the driver (:class:`FastrakClient`,
:class:`FastrakReader`) takes the same code path as with a real port. Query parameters:

============  =====================================================================  =========
parameter     meaning                                                                default
============  =====================================================================  =========
stations      receivers connected, stations 1..N                                     4
motion        a task (rand, rot, highrot, wrist_pivot), a .take directory or a .bvh   rand
baud          the line rate that limits the device's throughput                      115200
format        ascii or binary at power-up                                            ascii
units         inches or cm at power-up                                               inches
faults        a fault schedule (:mod:`armnet.fastrak.faults`), device seconds         none
busy_s        the ^Y self-test time                                                  10
power_on      1: start in the power-up self-test                                     0
seed          seed of the motion and of the faults' random bytes                     0
pace          ``realtime`` (never ahead of the wall clock) or ``free`` (as fast as   realtime
              the host reads: tests, batch)
parts         body parts of stations 1..4, e.g. ``torso,head,right_hand,right_upper_arm``  live four
              (a training session: the upper arm from the motion's ground truth)
============  =====================================================================  =========

The device runs on its own :class:`~armnet.fastrak.clock.DeviceClock` (``FastrakSerial.clock``, which the
client adopts for its waits and record stamps): device time passes only while the host waits for the device,
so a busy machine slows the device down instead of losing its records, and record counts and times are those of
the device cycle. The device stays powered while the process runs: reopening the same URL (as the reader does
after a fault) finds it where it was, as reopening a real port does. :func:`register_device` puts a device
built in code (e.g. the Blender add-on's emulated subject) behind a ``fastrak://NAME`` URL.

The ``motion`` parameter is resolved by a loader (:func:`set_motion_loader`); by default
:data:`MOTION_LOADER` = ``armnet.commands.motion_source:load_motion``, imported only when a URL needs it, so this
package stays a leaf.
"""

from __future__ import annotations

import importlib
import itertools
import threading
import urllib.parse
import weakref
from dataclasses import dataclass
from typing import Any, Callable

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from ..clock import DeviceClock
from ..device_model import FastrakDevice
from ..faults import parse_faults

SCHEME = "fastrak"
MOTION_LOADER = "armnet.commands.motion_source:load_motion"
PARAMS = ("stations", "motion", "baud", "format", "units", "faults", "busy_s", "power_on", "seed", "pace", "parts")

_motion_loader: Callable[..., Any] | None = None
_lock = threading.Lock()
_devices: dict[str, _Plugged] = {}
_names = itertools.count(1)
#: every FastrakSerial open now (what a leak check looks at)
OPEN_PORTS: weakref.WeakSet[FastrakSerial] = weakref.WeakSet()


@dataclass
class _Plugged:
    device: FastrakDevice
    clock: DeviceClock
    open_port: FastrakSerial | None = None


def set_motion_loader(loader: Callable[..., Any] | None) -> None:
    """``loader(spec, seed=...) -> SensorTrack`` resolves the ``motion`` parameter (None: the default)."""
    global _motion_loader
    _motion_loader = loader


def _load_motion(spec: str | None, seed: int, parts: str | None = None):
    loader = _motion_loader
    if loader is None:
        module, _, name = MOTION_LOADER.partition(":")
        loader = getattr(importlib.import_module(module), name)
    return loader(spec, seed=seed) if not parts else loader(spec, seed=seed, parts=parts)


def register_device(device: FastrakDevice, clock: DeviceClock | None = None, name: str | None = None) -> str:
    """Put ``device`` behind a URL (``fastrak://NAME``) and power it on at the clock's time; returns the URL."""
    clock = clock if clock is not None else DeviceClock()
    with _lock:
        name = name or f"device-{next(_names)}"
        url = f"{SCHEME}://{name}"
        if url in _devices:
            raise ValueError(f"{url} is already registered")
        device.power_on(clock.monotonic())
        _devices[url] = _Plugged(device, clock)
    return url


def unregister_device(url: str) -> None:
    """Forget a device (its URL can no longer be opened); an open port on it keeps working until closed."""
    with _lock:
        _devices.pop(url, None)


def device_for(url: str) -> tuple[FastrakDevice, DeviceClock]:
    """The device (and its clock) behind ``url``, made and powered on at the first call for that URL."""
    with _lock:
        plugged = _devices.get(url)
        if plugged is None:
            device, clock = _device_from_url(url)
            device.power_on(clock.monotonic())
            plugged = _devices[url] = _Plugged(device, clock)
        return plugged.device, plugged.clock


def _device_from_url(url: str) -> tuple[FastrakDevice, DeviceClock]:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != SCHEME:
        raise SerialException(f"expected a {SCHEME}:// URL, got {url!r}")
    if parts.netloc:
        raise SerialException(f"{url}: no device is registered under {parts.netloc!r}")
    try:
        query = {k: v[-1] for k, v in urllib.parse.parse_qs(parts.query, keep_blank_values=True,
                                                            strict_parsing=bool(parts.query)).items()}
    except ValueError as exc:
        raise SerialException(f"{url}: bad query: {exc}") from None
    unknown = sorted(set(query) - set(PARAMS))
    if unknown:
        raise SerialException(f"{url}: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(PARAMS)}")
    try:
        stations = int(query.get("stations", "4"))
        if not 1 <= stations <= 4:
            raise ValueError("stations must be 1..4")
        seed = int(query.get("seed", "0"))
        fmt, units, pace = query.get("format", "ascii"), query.get("units", "inches"), query.get("pace", "realtime")
        for what, value, allowed in (("format", fmt, ("ascii", "binary")), ("units", units, ("inches", "cm")),
                                     ("pace", pace, ("realtime", "free"))):
            if value not in allowed:
                raise ValueError(f"{what} must be one of {', '.join(allowed)}, not {value!r}")
        track = _load_motion(query.get("motion") or None, seed, query.get("parts") or None)
        device = FastrakDevice(track, connected=range(1, stations + 1), baud=int(query.get("baud", "115200")),
                               busy_s=float(query.get("busy_s", "10")), faults=parse_faults(query.get("faults")),
                               seed=seed, power_on_busy=query.get("power_on", "0") not in ("", "0"),
                               binary=fmt == "binary", centimetres=units == "cm")
    except ValueError as exc:
        raise SerialException(f"{url}: {exc}") from None
    return device, DeviceClock(realtime=pace == "realtime")


class FastrakSerial(SerialBase):
    """A pyserial port whose far end is an in-process :class:`FastrakDevice` (see the module docstring).
    Line settings are accepted and ignored; the device's ``baud`` limits its throughput."""

    is_open: bool

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.device: FastrakDevice | None = None
        self.clock: DeviceClock | None = None
        super().__init__(*args, **kwargs)

    # --- open / close -------------------------------------------------------------------------------------------
    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        device, clock = device_for(self._port)
        with _lock:
            plugged = _devices[self._port]
            if plugged.open_port is not None:
                raise SerialException(f"could not open port {self._port}: in use")
            if not device.plugged(clock.monotonic()):
                raise SerialException(f"could not open port {self._port}: the cable is pulled")
            plugged.open_port = self
            OPEN_PORTS.add(self)
        self.device, self.clock = device, clock
        self.is_open = True

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            with _lock:
                OPEN_PORTS.discard(self)
                plugged = _devices.get(self._port or "")
                if plugged is not None and plugged.open_port is self:
                    plugged.open_port = None
        super().close()

    def _reconfigure_port(self, force_update: bool = False) -> None:
        pass  # the emulated line needs no settings

    # --- bytes --------------------------------------------------------------------------------------------------
    def _live(self) -> tuple[FastrakDevice, DeviceClock]:
        if not self.is_open or self.device is None or self.clock is None:
            raise PortNotOpenError()
        now = self.clock.monotonic()
        self.device.advance(now)
        if not self.device.plugged(now):
            raise SerialException(f"{self._port}: device disconnected (the cable was pulled)")
        return self.device, self.clock

    @property
    def in_waiting(self) -> int:
        device, _ = self._live()
        return device.output_waiting

    def read(self, size: int = 1) -> bytes:
        device, clock = self._live()
        timeout = self._timeout
        deadline = None if timeout is None else clock.monotonic() + timeout
        data = bytearray()
        while True:
            data += device.take_output(size - len(data))
            if len(data) >= size or timeout == 0:
                break
            now = clock.monotonic()
            if deadline is not None and now >= deadline:
                break
            step = device.next_cycle_at if deadline is None else min(deadline, device.next_cycle_at)
            clock.advance_to(max(step, now))
            device, clock = self._live()
        return bytes(data)

    def write(self, data: bytes) -> int:
        device, clock = self._live()
        data = bytes(data)
        device.receive(data, clock.monotonic())
        return len(data)

    def flush(self) -> None:
        pass  # writes reach the device at once (and io's close() flushes a closed port)

    def reset_input_buffer(self) -> None:
        device, _ = self._live()
        device.take_output()

    def reset_output_buffer(self) -> None:
        self._live()

    @property
    def out_waiting(self) -> int:
        return 0

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True


class UrlTransport:
    """``device`` behind a ``fastrak://NAME`` URL while started (the pty transport's counterpart in process)."""

    def __init__(self, device: FastrakDevice, clock: DeviceClock | None = None) -> None:
        self.dev = device
        self.clock = clock if clock is not None else DeviceClock()
        self.path = ""
        self.device = ""  # no bare device: hosts open the URL

    def start(self) -> str:
        self.path = self.device = register_device(self.dev, self.clock)
        return self.path

    def stop(self) -> None:
        if self.path:
            unregister_device(self.path)
