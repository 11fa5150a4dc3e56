"""The device's clock: each record's sample index and device time, recovered from host arrival times.

A FASTRAK solves one station per cycle (``CYCLE_S`` = 1/120 s, shared by the active stations, reported in
increasing station order) and sends no timestamp. Host arrival times are a poor clock: records read in one chunk
share a time, a busy host reads late, and the host's and the device's oscillators drift apart. The device's clock
is recovered from two facts:

- **Station order.** From one record to the next the cycle count grows by the station-order step ``d`` (1..n for
  n active stations; the same station again is a full round, n). A single skipped record shows as a larger step.
- **The lower envelope of arrival.** A record never arrives before it was sent, so ``arrival - index * cycle``
  is the link's latency plus a constant: its minimum over a window (``window_s``, longer than any read chunk or
  host stall) is flat while cycles are counted right and steps up by whole rounds where whole rounds were lost.
  A step up of at least half a round adds those rounds; a step of ``restart_gap_s`` or more (a silence: a reset,
  an unplugged cable) is counted in single cycles, as the device's own grid may have restarted.

Device time is ``index * cycle_s`` from the first record (the device's own time base); :attr:`DeviceTimes.host_s`
maps it onto the arrival clock (a line through the lower envelope, so drift is absorbed) for relating samples to
host-stamped events. Chunking cannot change an index as long as the window holds promptly read records, so the
same stream read in chunks of 1 byte or 4 KB gets the same device times. A whole round lost inside one read chunk
is placed at the earliest record of that chunk whose lateness covers it (the arrival times cannot tell more).

:class:`LiveClock` is the causal form for a live stream (one batch of drained records at a time, no look-ahead):
the same station-order steps; without look-ahead a late batch cannot be told from lost rounds (a busy host or
device thread delays records by tens of milliseconds), so live counts lost cycles only across a silence of
``restart_gap_s`` or more (then from the batch's most promptly read record, its last). Whole rounds lost in a
shorter gap are rare on a real device (a damaged record loses one record, which the station order counts); the
take's clock, with its look-ahead, counts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

CYCLE_S = 1.0 / 120.0     # one FASTRAK solution cycle (120 Hz shared by the active stations)
WINDOW_S = 4.0            # lower-envelope window: longer than a read chunk (4 KB at 115200 baud: 0.36 s) or stall
RESTART_GAP_S = 1.0       # a silence this long: count the gap in single cycles (the device may have restarted)


@dataclass(frozen=True)
class DeviceTimes:
    """Per record: ``index`` (int64, cycles since the first record), ``device_s`` (= index * cycle_s), and the
    fitted map onto the arrival clock ``host_s = host_offset_s + device_s * host_rate``."""

    index: np.ndarray
    device_s: np.ndarray
    cycle_s: float
    host_offset_s: float
    host_rate: float

    @property
    def host_s(self) -> np.ndarray:
        """Device times on the host's arrival clock (seconds), e.g. to compare with host-stamped events."""
        return self.host_offset_s + self.device_s * self.host_rate

    def to_device(self, host_s) -> np.ndarray:
        """Host arrival-clock times (seconds) as device times."""
        return (np.asarray(host_s, float) - self.host_offset_s) / self.host_rate


def station_steps(stations: np.ndarray, active: Sequence[int]) -> np.ndarray:
    """The station-order step (cycles, 1..n) from each record to the next (N-1,)."""
    active = sorted(int(s) for s in active)
    n = len(active)
    lut = np.full(256, -1, dtype=np.int64)
    lut[active] = np.arange(n)
    pos = lut[np.asarray(stations, dtype=np.int64)]
    if np.any(pos < 0):
        bad = sorted(set(np.asarray(stations)[pos < 0].tolist()))
        raise ValueError(f"records of station(s) {bad}, not among the active stations {active}")
    d = (pos[1:] - pos[:-1]) % n
    d[d == 0] = n
    return d


def window_min_forward(x: np.ndarray, w: int) -> np.ndarray:
    """``min(x[i:i+w])`` for every i (the window shortened at the end), O(N) (van Herk / Gil-Werman)."""
    n = len(x)
    w = max(1, min(int(w), n))
    if n == 0 or w == 1:
        return x.copy()
    m = -(-n // w) * w
    p = np.full(m + w, np.inf)
    p[:n] = x
    blocks = p[:m].reshape(-1, w)
    pre = np.minimum.accumulate(blocks, axis=1).reshape(-1)                 # min from the block's start to j
    suf = np.minimum.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].reshape(-1)  # min from j to the block's end
    pre = np.concatenate([pre, np.full(w, np.inf)])
    i = np.arange(n)
    return np.minimum(suf[i], pre[i + w - 1])


def device_times(stations, arrival_s, active: Sequence[int] | None = None, *, cycle_s: float = CYCLE_S,
                 window_s: float = WINDOW_S, restart_gap_s: float = RESTART_GAP_S) -> DeviceTimes:
    """Sample indices and device times of records in arrival order (see the module docstring).

    ``stations`` (N,) station numbers, ``arrival_s`` (N,) host arrival times (seconds, non-decreasing within a
    stream; NaN not allowed), ``active``: the device's active stations (default: those present)."""
    st = np.asarray(stations, dtype=np.int64).reshape(-1)
    a = np.asarray(arrival_s, dtype=float).reshape(-1)
    if len(st) != len(a):
        raise ValueError(f"{len(st)} stations but {len(a)} arrival times")
    n_rec = len(st)
    if n_rec == 0:
        z = np.zeros(0)
        return DeviceTimes(np.zeros(0, np.int64), z, cycle_s, 0.0, 1.0)
    if not np.all(np.isfinite(a)):
        raise ValueError("records without arrival times (NaN): no device clock can be recovered")
    active = sorted(set(int(s) for s in (active if active is not None else np.unique(st))))
    n = len(active)
    d = station_steps(st, active)
    k = np.concatenate([[0], np.cumsum(d)]).astype(np.int64)
    # gaps the station order cannot see: from the forward lower envelope of arrival - index * cycle
    w = max(2, int(round(window_s / cycle_s)))
    r = a - k * cycle_s
    env = window_min_forward(r, w)
    jump = np.diff(env)
    extra = np.zeros(n_rec - 1, dtype=np.int64)
    restart = jump >= restart_gap_s
    rounds = np.floor(jump / (n * cycle_s) + 0.5).astype(np.int64)
    extra[~restart] = n * np.maximum(rounds[~restart], 0)
    cycles = np.floor(jump / cycle_s + 0.5).astype(np.int64)
    extra[restart] = np.maximum(cycles[restart], 0)
    if extra.any():
        k = k + np.concatenate([[0], np.cumsum(extra)])
    dev = k * cycle_s
    off, rate = _host_map(dev, a, w)
    return DeviceTimes(k, dev, cycle_s, off, rate)


def _host_map(dev: np.ndarray, a: np.ndarray, w: int) -> tuple[float, float]:
    """The line ``a = off + rate * dev`` below every record that lies closest to them overall (the lower convex
    hull's edge over the mean device time: the linear programme of one-way clock synchronisation), through the
    most promptly read record of each block of ``w // 8`` records."""
    n = len(a)
    b = max(1, w // 8)
    m = n // b
    if m < 2:
        return float(np.min(a - dev)), 1.0
    r = (a - dev)[: m * b].reshape(m, b)
    j = np.argmin(r, axis=1) + np.arange(m) * b
    x, y = dev[j], a[j]
    hull: list[int] = []
    for i in range(m):  # lower hull, x increasing (monotone chain)
        while len(hull) >= 2:
            i0, i1 = hull[-2], hull[-1]
            if (x[i1] - x[i0]) * (y[i] - y[i0]) - (y[i1] - y[i0]) * (x[i] - x[i0]) <= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    if len(hull) < 2 or x[hull[-1]] <= x[hull[0]]:
        return float(np.min(a - dev)), 1.0
    xm = float(np.mean(dev))
    hx = x[hull]
    e = int(np.clip(np.searchsorted(hx, xm) - 1, 0, len(hull) - 2))
    i0, i1 = hull[e], hull[e + 1]
    rate = float((y[i1] - y[i0]) / (x[i1] - x[i0]))
    off = float(y[i0] - rate * x[i0])
    off += float(np.min(a - (off + rate * dev)))  # no record arrives before its fitted send time
    return off, rate


class LiveClock:
    """The device clock on a live stream, causally: feed each batch of drained records (:meth:`add`) and get
    their sample indices and device times at once (see the module docstring)."""

    def __init__(self, active: Sequence[int], cycle_s: float = CYCLE_S, restart_gap_s: float = RESTART_GAP_S,
                 drift_per_s: float = 2e-4):
        self.active = tuple(sorted(int(s) for s in active))
        if not self.active:
            raise ValueError("a device clock needs at least one active station")
        self.n = len(self.active)
        self.cycle_s = float(cycle_s)
        self.restart_gap_s = float(restart_gap_s)
        self.drift_per_s = float(drift_per_s)  # how fast the envelope may rise (device slower than host)
        self._lut = {s: i for i, s in enumerate(self.active)}
        self._pos: int | None = None
        self._k = -1
        self._last_a = float("nan")
        self._env = float("inf")   # running lower envelope of arrival - index * cycle

    def add(self, stations: Sequence[int], arrival_s: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Indices (int64) and device times (s) of a batch of records in arrival order (a record of a station
        that is not active gets its predecessor's index): :meth:`add_records`' rule as arrays."""
        k, t = self.add_floats(stations, arrival_s)
        return np.array(k, dtype=np.int64), np.array(t, dtype=float)

    def add_records(self, records) -> tuple[list[int], list[float]]:
        """:meth:`add_floats` of a batch of :class:`armnet.fastrak.codec.Record` (``station``, ``arrival_s``)."""
        return self.add_floats([r.station for r in records], [r.arrival_s for r in records])

    def add_floats(self, stations: Sequence[int], arrival_s: Sequence[float]) -> tuple[list[int], list[float]]:
        """The clock's one rule in plain Python numbers (a live batch is a few records: no numpy per call):
        indices and device times (s) as lists, in arrival order."""
        cyc, n, lut = self.cycle_s, self.n, self._lut
        k, pos = self._k, self._pos
        ks: list[int] = []
        for s in stations:
            p = lut.get(int(s))
            if p is None:  # not an active station (a damaged stream): it takes no cycle of its own
                ks.append(max(k, 0))
                continue
            if pos is None:
                k = 0
            else:
                step = (p - pos) % n
                k += step if step else n
            pos = p
            ks.append(k)
        if not ks:
            return ks, []
        a = [float(v) for v in arrival_s]
        first = self._k < 0
        if not first:
            late = a[-1] - ks[-1] * cyc - self._env   # the batch's last record is its most promptly read
            if late >= self.restart_gap_s:  # a silence: count it (shorter lateness is the host's, see above)
                extra = max(0, math.floor(late / cyc + 0.5))
                ks = [v + extra for v in ks]
        r = min(av - kv * cyc for av, kv in zip(a, ks))
        if first or r < self._env:
            self._env = r
        else:  # follow a device slower than the host slowly upward
            self._env = min(r, self._env + self.drift_per_s * max(0.0, a[-1] - self._last_a))
        self._k, self._pos, self._last_a = ks[-1], pos, a[-1]
        return ks, [v * cyc for v in ks]
