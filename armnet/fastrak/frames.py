"""Complete frames from a record stream: one record of every station from one output cycle. The one rule the
reader's ``latest_frame``, the Blender add-on's solver thread and the bake of a take all follow.

The FASTRAK reports the active stations of one cycle in increasing station order, so a record whose station is
not above the previous record's starts a new cycle; a frame is complete when the highest station's record
arrives and every station has reported in that cycle (a damaged or lost record drops its cycle's frame).
``armnet.spine.complete_frame_rows`` applies the same rule column-wise to a take's rows (``Take.frames()``); a
frame's time is its last record's device time (``armnet.device_clock``), not its arrival.
"""

from __future__ import annotations

from typing import Iterable, Sequence

from .codec import Record


class FrameAssembler:
    """Feed records in arrival order (:meth:`add`); complete frames (station -> Record) come out."""

    def __init__(self, stations: Sequence[int]) -> None:
        self.stations = tuple(sorted(int(s) for s in stations))
        if not self.stations:
            raise ValueError("a frame needs at least one station")
        self._last_station = self.stations[-1]
        self.partial: dict[int, Record] = {}   # the cycle in progress
        self._prev = 0

    def add(self, rec: Record) -> dict[int, Record] | None:
        """The frame ``rec`` completes, else None."""
        if rec.station <= self._prev:
            self.partial = {}  # a new output cycle began
        self._prev = rec.station
        self.partial[rec.station] = rec
        if rec.station == self._last_station and all(s in self.partial for s in self.stations):
            done, self.partial = self.partial, {}
            return done
        return None


def complete_frames(records: Iterable[Record], stations: Sequence[int]) -> list[dict[int, Record]]:
    """Every complete frame of ``records`` (in arrival order)."""
    asm = FrameAssembler(stations)
    return [f for f in map(asm.add, records) if f is not None]
