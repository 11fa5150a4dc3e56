"""Helpers shared by the FASTRAK tests: a small known motion, the emulator on either transport (the in-process
``fastrak://`` URL on a free-running device clock, or a real pty), and raw serial I/O that waits on the port's
clock (the device clock of a URL port, the wall clock of a pty).

Nothing here counts records by sleeping: waits are for a condition or a time on the device's clock, and rates
and counts come from the device cycle (``Emulator.sent_log`` holds each record's device time).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time

import numpy as np
import pytest
import serial

from armnet.fastrak.clock import WALL, Clock, DeviceClock
from armnet.fastrak.codec import Layout, Record
from armnet.fastrak.emulator import Emulator
from armnet.poses import Poses, SensorTrack
from armnet.rotations import matrix_from_euler_zyx

TRANSPORTS = ("url", "pty")  # the emulator's; test_fastrak_driver adds a real device (ARMNET_FASTRAK_PORT)
WAIT_S = 20.0                # a wall-clock guard on condition waits only (pytest-timeout is the outer one)
_WALL_MINUS_MONO = time.time() - time.monotonic()


def small_track(stations=(1, 2, 3, 4), duration_s: float = 4.0, rate_hz: float = 120.0,
                stylus: bool = False) -> SensorTrack:
    """Each station moves on its own slow curve in front of and below the transmitter (x > 0, z > 0),
    turning through azimuth, elevation and roll; with ``stylus``, station 1's button is down every other
    second."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    out = {}
    for s in stations:
        pos = np.stack([0.4 + 0.05 * s + 0.1 * np.sin(t + s), 0.2 * np.cos(0.7 * t + s) - 0.1 * s,
                        0.3 + 0.1 * np.sin(1.3 * t)], axis=1)
        rot = matrix_from_euler_zyx(2.5 * np.sin(0.5 * t + s), 1.2 * np.sin(0.3 * t + s), 2.8 * np.cos(0.4 * t))
        out[s] = Poses(pos, rot)
    buttons = {1: (np.floor(t) % 2).astype(int)} if stylus and 1 in stations else {}
    return SensorTrack(t, out, buttons)


@contextlib.contextmanager
def running_emulator(track: SensorTrack | None = None, transport: str = "pty", **kwargs):
    """An emulator on ``transport``: ``url`` runs on a free-running DeviceClock (as fast as the host reads)."""
    kwargs.setdefault("busy_s", 0.3)
    if transport == "url":
        kwargs.setdefault("clock", DeviceClock(realtime=False))
    emu = Emulator(track if track is not None else small_track(), transport=transport, **kwargs)
    emu.start()
    try:
        yield emu
    finally:
        emu.stop()


def device_elapsed(emu: Emulator, arrival_s: float) -> float:
    """A host arrival stamp (``Record.arrival_s``) as seconds since the emulator's power-on, on its clock."""
    if emu.clock is WALL:
        return arrival_s - _WALL_MINUS_MONO - emu.model._t0
    return arrival_s - emu.model._t0


def port_clock(port) -> Clock:
    return getattr(port, "clock", None) or WALL


def wait_for(condition, timeout_s: float = WAIT_S, what: str = "condition") -> None:
    """Wait (polling, wall clock) until ``condition()`` is true; fail the test if it never is."""
    end = time.monotonic() + timeout_s
    pause = threading.Event()
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")
        pause.wait(0.002)


def open_port(path: str, timeout_s: float = 0.5) -> serial.Serial:
    """Plain pyserial on a pty path or a ``fastrak://`` URL."""
    return serial.serial_for_url(path, 115200, timeout=timeout_s, xonxoff=False, rtscts=False)


def read_exactly(port, n: int, timeout_s: float = 1.0) -> bytes:
    clock = port_clock(port)
    end = clock.monotonic() + timeout_s
    data = b""
    while len(data) < n and clock.monotonic() < end:
        data += port.read(n - len(data))
    return data


def read_for(port, seconds: float) -> bytes:
    """Everything that comes within ``seconds`` on the port's clock."""
    clock = port_clock(port)
    end = clock.monotonic() + seconds
    data = b""
    while clock.monotonic() < end:
        data += port.read(4096)
    return data


def read_line(port, timeout_s: float = 1.0) -> bytes:
    """Bytes up to and including the next CR LF."""
    clock = port_clock(port)
    end = clock.monotonic() + timeout_s
    data = b""
    while not data.endswith(b"\r\n") and clock.monotonic() < end:
        data += port.read(1)
    return data


def command(port, data: bytes, settle_s: float = 0.03) -> None:
    """Send and let the device act on it (``settle_s`` on the port's clock)."""
    port.write(data)
    port.flush()
    port_clock(port).sleep(settle_s)


def reencode(rec: Record, items, binary: bool) -> bytes:
    """The bytes a record must have had on the line (exact for both formats: ASCII text round-trips,
    binary values are float32)."""
    return Layout(items, binary).encode(rec.station, rec.status, rec.values)


def nearest_sample_error(track: SensorTrack, station: int, pos_m: np.ndarray, rot: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation error (Frobenius) against the true sample that matches best (position
    plus 1 cm per unit of rotation error, so slow-moving stretches cannot pair a pose with its neighbour):
    how well a reported pose matches some true pose."""
    poses = track.stations[station]
    d = np.linalg.norm(poses.pos - pos_m, axis=1)
    r = np.linalg.norm(poses.rot - rot, axis=(1, 2))
    i = int(np.argmin(d + 0.01 * r))
    return float(d[i]), float(r[i])


# --- leak guard -------------------------------------------------------------------------------------------------

def _open_ttys() -> set[str]:
    fds = "/proc/self/fd"
    if not os.path.isdir(fds):
        return set()
    out = set()
    for fd in os.listdir(fds):
        try:
            target = os.readlink(os.path.join(fds, fd))
        except OSError:
            continue
        if target.startswith(("/dev/pts/", "/dev/ptmx", "/dev/tty")):
            out.add(f"fd {fd} -> {target}")
    return out


def _open_url_ports() -> set[str]:
    from armnet.fastrak.transports import url

    with url._lock:
        return {f"{p.port} ({id(p):x})" for p in url.OPEN_PORTS}


@contextlib.contextmanager
def no_leaks(grace_s: float = 3.0):
    """Fail if the block leaves a thread, a pty / tty descriptor or an open ``fastrak://`` port behind."""
    threads = set(threading.enumerate())
    ttys, ports = _open_ttys(), _open_url_ports()
    yield

    def left():
        return ([t.name for t in threading.enumerate() if t not in threads and t.is_alive()],
                sorted(_open_ttys() - ttys), sorted(_open_url_ports() - ports))

    end = time.monotonic() + grace_s
    pause = threading.Event()
    while any(left()) and time.monotonic() < end:
        pause.wait(0.01)
    t, f, p = left()
    if t or f or p:
        pytest.fail(f"left behind: threads {t}, descriptors {f}, open fastrak ports {p}", pytrace=False)
