"""Causal smoothing of a model's outputs over time: a property of the model file (metadata key ``"smoothing"``).

The network's ``swivel`` output (cos, sin) of each frame is filtered, per stream (one per arm), before it is decoded
into an elbow; a file without the key is not filtered. The filters are causal (a frame's output depends on that frame
and earlier ones only) and work on the frames' times, so the same motion sampled at 30 or 120 Hz is smoothed alike:

- ``{"kind": "ema", "tau_s": 0.05}``: an exponential moving average of time constant ``tau_s`` seconds,
  ``y += alpha * (x - y)`` with ``alpha = 1 - exp(-dt / tau_s)`` for a frame ``dt`` seconds after the previous one.
- ``{"kind": "one_euro", "min_cutoff_hz": 1.0, "beta": 0.5, "d_cutoff_hz": 1.0}``: the One-Euro filter (Casiez,
  Roussel, Vogel 2012): a first-order low-pass whose cut-off rises with the output's speed,
  ``min_cutoff_hz + beta * |dx/dt|`` (``|dx/dt|`` the (cos, sin) vector's speed per second, itself low-passed at
  ``d_cutoff_hz``), so a still arm is smoothed a lot and a moving one little. Each low-pass step uses
  ``alpha = 1 - exp(-2 pi f_c dt)`` (the exact first-order filter over ``dt``, rate independent).

The first frame of a stream passes unchanged; a frame whose time is not after the stream's previous one starts the
stream afresh (as the temporal features do), and so does :meth:`OutputFilter.reset`. Non-finite outputs pass
unchanged and leave the state alone (the predictor gives those frames the heuristic's elbow).
"""

from __future__ import annotations

import math

KINDS = ("ema", "one_euro")
MAX_TAU_S = 10.0
MAX_CUTOFF_HZ = 1000.0


def check(spec) -> dict | None:
    """A validated copy of a ``smoothing`` metadata value (None: no smoothing); ValueError naming what is wrong."""
    if spec is None:
        return None
    if not isinstance(spec, dict) or spec.get("kind") not in KINDS:
        raise ValueError(f"smoothing {spec!r}: must be an object with kind one of {', '.join(KINDS)}")

    def number(key: str, lo: float, hi: float, default=None, lo_open: bool = True) -> float:
        v = spec.get(key, default)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v <= hi
        ok = ok and (v > lo if lo_open else v >= lo)
        if not ok:
            raise ValueError(f"smoothing {key} {v!r} is not a number within {'(' if lo_open else '['}{lo:g}, {hi:g}]")
        return float(v)

    if spec["kind"] == "ema":
        return {"kind": "ema", "tau_s": number("tau_s", 0.0, MAX_TAU_S)}
    return {"kind": "one_euro", "min_cutoff_hz": number("min_cutoff_hz", 0.0, MAX_CUTOFF_HZ),
            "beta": number("beta", 0.0, 1e6, lo_open=False),
            "d_cutoff_hz": number("d_cutoff_hz", 0.0, MAX_CUTOFF_HZ, default=1.0)}


class OutputFilter:
    """Per-stream state of one ``smoothing`` spec (:func:`check`) over 2-vector outputs, in plain floats: the same
    arithmetic for a batch of frames (:meth:`rows`) and a live frame (:meth:`one`)."""

    def __init__(self, spec: dict):
        self.spec = check(spec)
        self.reset()

    def reset(self) -> None:
        self._state: dict[str, list] = {}  # stream -> [t, y0, y1, speed]

    def last_time(self, stream: str) -> float | None:
        s = self._state.get(stream)
        return s[0] if s else None

    def one(self, stream: str, t: float, y: list) -> list:
        """The filtered output of one frame (``y`` a list of 2 floats) at time ``t`` s; updates the stream."""
        y0, y1 = float(y[0]), float(y[1])
        if not (math.isfinite(y0) and math.isfinite(y1)):
            return [y0, y1]
        s = self._state.get(stream)
        if s is None or not t > s[0]:
            self._state[stream] = [t, y0, y1, 0.0]
            return [y0, y1]
        dt = t - s[0]
        spec = self.spec
        if spec["kind"] == "ema":
            a = 1.0 - math.exp(-dt / spec["tau_s"])
        else:
            speed = math.hypot(y0 - s[1], y1 - s[2]) / dt
            ad = 1.0 - math.exp(-2.0 * math.pi * spec["d_cutoff_hz"] * dt)
            s[3] += ad * (speed - s[3])
            a = 1.0 - math.exp(-2.0 * math.pi * (spec["min_cutoff_hz"] + spec["beta"] * s[3]) * dt)
        s[0], s[1], s[2] = t, s[1] + a * (y0 - s[1]), s[2] + a * (y1 - s[2])
        return [s[1], s[2]]

    def rows(self, stream: str, t, y) -> list:
        """The filtered outputs of consecutive frames (``t`` N floats, ``y`` N rows of 2 floats), oldest first."""
        return [self.one(stream, float(tt), row) for tt, row in zip(t, y)]
