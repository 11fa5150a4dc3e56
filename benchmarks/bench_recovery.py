"""FASTRAK fault recovery: the reader (default settings: 2 s watchdog, 50 ms command gap) recording a take from the
emulator over a real pty while faults strike. Prints ``name=value`` lines.

- ``recover_after_replug_s``: from the port's return (the emulator recreates the pty and its link) to the first
  new row in the take, worst over five cable pulls within 4 s (the link is unlinked while pulled; returns that a
  next pull cuts short before any row came are not counted, the last return always is).
- ``recover_after_silence_s``: from the end of a 5 s silence of the device (its self-test, the port stays open;
  it comes back with its saved configuration, not streaming) to the first new row in the take.
- ``rows_lost_before_faults``: records the emulator sent intact while the reader was streaming (from the first row
  after the previous return, or the start, to 50 ms before each fault) that are not in the take (must be 0).
  Records sent while the port was away or before the host reopened it (pyserial flushes input on open) never
  reached the host and are not counted.
Both targets: <= 3 s.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from armnet.fastrak.codec import Layout
from armnet.fastrak.emulator import Emulator
from armnet.fastrak.faults import Fault
from armnet.fastrak.reader import FastrakReader
from armnet.poses import Poses, SensorTrack
from armnet.rotations import matrix_from_euler_zyx
from armnet.takes import TakeWriter, open_take

ITEMS = (2, 11, 1)
PULLS = ((1.0, 0.5), (1.8, 0.3), (2.5, 0.9), (3.8, 0.2), (4.4, 0.6))  # (at s, unplugged s): five within 4 s
SILENCE = (1.0, 5.0)


def track(stations=(1, 2, 3, 4)) -> SensorTrack:
    t = np.arange(0.0, 10.0, 1 / 120)
    return SensorTrack(t, {s: Poses(np.stack([0.4 + 0.1 * np.sin(t + s), 0.1 * np.cos(t), 0.3 + 0 * t], 1),
                                    matrix_from_euler_zyx(t, 0 * t, 0 * t)) for s in stations})


def record(faults: list[Fault], seconds: float, tmp: Path, name: str):
    """Run the emulator with ``faults`` and record a take for ``seconds``; (take, emulator, host-minus-emulator
    clock offset)."""
    emu = Emulator(track(), faults=faults, busy_s=10.0, transport="pty")  # a ^Y: a real 10 s self-test
    emu.start()
    offset = time.time() - time.monotonic()
    reader = FastrakReader(emu.path, binary=True, items=ITEMS)
    writer = TakeWriter(tmp / f"{name}.take", labels={"user": "bench", "task": name, "run": 1},
                        stations={s: f"s{s}" for s in (1, 2, 3, 4)}, units="inches", output_list=list(ITEMS))
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            time.sleep(0.02)
            writer.append(reader.drain_records())
    finally:
        reader.close()
        writer.append(reader.drain_records())
        writer.close()
        emu.stop()
    return open_take(writer.path), emu, offset


def rows_lost(take, emu, windows) -> int:
    """Records sent intact within the (start, end) windows (emulator seconds) and missing from the take."""
    layout = Layout(ITEMS, True)
    got = {layout.encode(r.station, r.status, r.values) for r in take.to_records()}
    return sum(1 for t, _, data, ok in emu.sent_log if ok and data not in got
               and any(a <= t - emu.model._t0 < b for a, b in windows))


def first_row_after(arrivals_emu_s: np.ndarray, t: float) -> float:
    later = arrivals_emu_s[arrivals_emu_s > t]
    return float(later[0]) if len(later) else float("inf")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        take, emu, offset = record([Fault("cable", at, arg) for at, arg in PULLS], 9.0, tmp, "replug")
        arrivals = np.sort(take.rows["arrival_s"] - offset - emu.model._t0)
        worst = 0.0
        windows, streaming_since = [], 0.5  # the first half second: the reader connecting
        for i, (at, arg) in enumerate(PULLS):
            windows.append((streaming_since, at - 0.05))
            back = at + arg
            first = first_row_after(arrivals, back)
            nxt = PULLS[i + 1][0] if i + 1 < len(PULLS) else float("inf")
            counted = first < nxt
            note = "" if counted else " (cut short by the next pull)"
            print(f"replug_{i + 1}_recovery_s={first - back:.3f}{note}")
            if counted or i + 1 == len(PULLS):
                worst = max(worst, first - back)
            streaming_since = first if counted else float("inf")
        print(f"recover_after_replug_s={worst:.3f}")
        lost = rows_lost(take, emu, windows)

        take, emu, offset = record([Fault("busy", *SILENCE)], 10.0, tmp, "silence")
        arrivals = np.sort(take.rows["arrival_s"] - offset - emu.model._t0)
        back = SILENCE[0] + SILENCE[1]
        print(f"recover_after_silence_s={first_row_after(arrivals, back) - back:.3f}")
        lost += rows_lost(take, emu, [(0.5, SILENCE[0] - 0.05)])
        print(f"rows_lost_before_faults={lost}")


if __name__ == "__main__":
    main()
