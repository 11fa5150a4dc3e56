"""Clocks for the FASTRAK host and its emulated device: the wall clock, or the device clock of an in-process
emulator (:class:`DeviceClock`) that the host's sleeps, timeouts and arrival stamps then run on.

A clock gives ``monotonic()`` (seconds, for timeouts), ``time()`` (seconds, the stamp put on records) and
``sleep(seconds, stop=None) -> bool`` (True when ``stop`` was set, so a closing thread exits at once).
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def monotonic(self) -> float: ...

    def time(self) -> float: ...

    def sleep(self, seconds: float, stop: threading.Event | None = None) -> bool: ...


class WallClock:
    """The host's own clocks: ``time.monotonic`` for timeouts, ``time.time`` for record stamps."""

    def monotonic(self) -> float:
        return time.monotonic()

    def time(self) -> float:
        return time.time()

    def sleep(self, seconds: float, stop: threading.Event | None = None) -> bool:
        if stop is None:
            time.sleep(max(0.0, seconds))
            return False
        return stop.wait(max(0.0, seconds))


WALL = WallClock()


class DeviceClock:
    """The clock of an in-process device, in device seconds from 0.

    It moves only when the host waits for the device (a sleep, or a read that finds nothing to read), so a host
    that is descheduled on a busy machine loses no device time and no records: the device simply waits for it.
    ``realtime``: never run ahead of the wall clock (a live host sees a device at its true speed); a lag behind the
    wall clock (the host was descheduled, or nobody had the port open) is made up for at most ``MAX_LAG_S``, so
    the device never fast-forwards. Otherwise time jumps at once (tests, batch)."""

    MAX_LAG_S = 0.25

    def __init__(self, realtime: bool = True) -> None:
        self.realtime = realtime
        self._now = 0.0
        self._wall0 = time.monotonic()
        self._lock = threading.Lock()

    def monotonic(self) -> float:
        return self._now

    def time(self) -> float:
        return self._now

    def advance_to(self, t: float, stop: threading.Event | None = None) -> bool:
        """Move device time forward to ``t`` (never back); True if ``stop`` was set while waiting."""
        if self.realtime:
            lag = time.monotonic() - self._wall0 - self._now
            if lag > self.MAX_LAG_S:
                self._wall0 += lag - self.MAX_LAG_S
            ahead = t - (time.monotonic() - self._wall0)
            if ahead > 0:
                if stop is not None:
                    if stop.wait(ahead):
                        return True
                else:
                    time.sleep(ahead)
        with self._lock:
            self._now = max(self._now, t)
        return stop is not None and stop.is_set()

    def sleep(self, seconds: float, stop: threading.Event | None = None) -> bool:
        return self.advance_to(self._now + max(0.0, seconds), stop)
