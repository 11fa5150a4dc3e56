"""Helpers shared by the FASTRAK tests: a small known motion, an emulator on a real pty, raw serial I/O."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import serial

from armnet.fastrak.codec import Layout, Record
from armnet.fastrak.emulator import Emulator
from armnet.poses import Poses, SensorTrack
from armnet.rotations import matrix_from_euler_zyx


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
def running_emulator(track: SensorTrack | None = None, **kwargs):
    kwargs.setdefault("busy_s", 0.3)
    emu = Emulator(track if track is not None else small_track(), **kwargs)
    emu.start()
    try:
        yield emu
    finally:
        emu.stop()


def open_port(path: str, timeout_s: float = 0.5) -> serial.Serial:
    return serial.Serial(path, 115200, timeout=timeout_s, xonxoff=False, rtscts=False)


def read_exactly(port: serial.Serial, n: int, timeout_s: float = 1.0) -> bytes:
    end = time.monotonic() + timeout_s
    data = b""
    while len(data) < n and time.monotonic() < end:
        data += port.read(n - len(data))
    return data


def read_line(port: serial.Serial, timeout_s: float = 1.0) -> bytes:
    """Bytes up to and including the next CR LF."""
    end = time.monotonic() + timeout_s
    data = b""
    while not data.endswith(b"\r\n") and time.monotonic() < end:
        data += port.read(1)
    return data


def command(port: serial.Serial, data: bytes, settle_s: float = 0.03) -> None:
    port.write(data)
    port.flush()
    time.sleep(settle_s)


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
