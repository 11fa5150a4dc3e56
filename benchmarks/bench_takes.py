"""Takes and procedural motion: write/read throughput of a one-minute four-station take, and motion generation.

Prints ``name=value`` lines (seconds, rows per second)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from armnet.body import THESIS_USERS
from armnet.motion import TASKS, task_motion
from armnet.takes import TakeLabels, open_take, write_take_from_track
from armnet.virtual_sensors import sensor_track

PARTS = ("torso", "head", "right_hand", "left_hand")


def main() -> None:
    user = THESIS_USERS["B"]
    for task in TASKS:
        t0 = time.perf_counter()
        motion = task_motion(task, user, seed=1)
        print(f"motion_{task}_s={time.perf_counter() - t0:.3f}")
        print(f"motion_{task}_frames={len(motion)}")
    motion = task_motion("rand", user, seed=1)
    cap = sensor_track(motion, parts=PARTS, seed=1)
    track, cal = cap.track, cap.calibration
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "B-rand-1.take"
        t0 = time.perf_counter()
        write_take_from_track(path, track, cal, TakeLabels("B", "rand", 1))
        dt = time.perf_counter() - t0
        take = open_take(path)
        n = len(take)
        print(f"take_rows={n}")
        print(f"take_write_rows_per_s={n / dt:.0f}")
        t0 = time.perf_counter()
        take = open_take(path)
        print(f"take_open_rows_per_s={n / (time.perf_counter() - t0):.0f}")
        t0 = time.perf_counter()
        take.sensor_track()
        print(f"take_sensor_track_s={time.perf_counter() - t0:.3f}")
        print(f"take_bytes_per_minute={(path / 'records.bin').stat().st_size / (track.t[-1] - track.t[0]) * 60:.0f}")


if __name__ == "__main__":
    main()
