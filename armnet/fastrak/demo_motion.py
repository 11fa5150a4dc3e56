"""A small procedural SensorTrack: the emulator's no-files default until ``armnet.motion`` provides the
thesis tasks. Stations 1 head, 2 torso, 3 right hand, 4 left hand, about 0.6 m in front of and 0.4 m below a
ceiling-mounted transmitter (+X forward, +Y right, +Z down)."""

from __future__ import annotations

import numpy as np

from armnet.poses import Poses, SensorTrack
from armnet.rotations import matrix_from_euler_zyx


def demo_track(duration_s: float = 20.0, rate_hz: float = 120.0, stations=(1, 2, 3, 4)) -> SensorTrack:
    """Slow sway of head and torso and both hands circling in front of the body; stylus button on station 1
    pressed for the middle second of every four."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    w = 2 * np.pi * t
    base = {1: (0.60, 0.00, 0.10), 2: (0.62, 0.00, 0.45), 3: (0.35, 0.25, 0.55), 4: (0.35, -0.25, 0.55)}
    out = {}
    for s in stations:
        b = np.array(base[(s - 1) % 4 + 1])
        amp = 0.02 if s in (1, 2) else 0.12
        pos = b + amp * np.stack([np.sin(0.3 * w + s), np.cos(0.25 * w + s), 0.5 * np.sin(0.4 * w)], axis=1)
        rot = matrix_from_euler_zyx(np.pi + 0.3 * np.sin(0.2 * w + s), 0.2 * np.sin(0.15 * w), 0.4 * np.sin(0.1 * w))
        out[s] = Poses(pos, rot)
    buttons = {1: ((t % 4.0) >= 1.5) & ((t % 4.0) < 2.5)} if 1 in stations else {}
    return SensorTrack(t, out, {k: v.astype(int) for k, v in buttons.items()})
