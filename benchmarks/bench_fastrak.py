"""FASTRAK benchmarks: parser throughput and the emulator's achieved output rate. Prints ``name=value`` lines.

- ``parse_records_per_s``: ASCII records (the real capture's format; the capture itself when
  ``ARMNET_FASTRAK_CAPTURE`` names it) through :class:`StreamParser` in 4 KiB chunks, per CPU second of this
  process (so other load on a shared machine does not distort it; ``parse_records_per_wall_s`` is the
  wall-clock figure). Target >= 100000.
- ``parse_binary_records_per_s``: the same for binary ``2,11,1`` records.
- ``emulator_rate_ratio``: per-station record rate a :class:`FastrakReader` receives over a pty in continuous
  mode divided by the nominal 120/N Hz, worst of N = 1..4 (each also printed). Target 0.97-1.03.
- ``reader_latency_ms_p50`` / ``_p99``: from the emulator's measurement cycle that made a record (its device time
  in ``sent_log``) to the reader having it parsed (the wire time of a real line, about 3 ms for these 33 bytes at 115200 baud, comes on top).
"""

from __future__ import annotations

import os
import random
import time

import numpy as np

from armnet.fastrak.codec import Layout, StreamParser
from armnet.fastrak.emulator import Emulator
from armnet.fastrak.reader import FastrakReader
from armnet.poses import Poses, SensorTrack
from armnet.rotations import matrix_from_euler_zyx

CAPTURE_LIST = (0, 2, 0, 0, 11, 1)


def synthetic_stream(items, binary: bool, n: int = 100_000) -> bytes:
    rng = random.Random(0)
    layout = Layout(items, binary)
    out = []
    for i in range(n):
        q = np.array([rng.gauss(0, 1) for _ in range(4)])
        q /= np.linalg.norm(q)
        out.append(layout.encode(i % 4 + 1, " ", {2: tuple(rng.uniform(-60, 60) for _ in range(3)),
                                                 11: tuple(q.tolist())}))
    return b"".join(out)


def parse_rate(data: bytes, items, binary: bool, repeats: int = 3) -> tuple[float, float]:
    """Best of ``repeats``: (records per CPU second, records per wall-clock second)."""
    best_cpu = best_wall = 0.0
    for _ in range(repeats):
        parser = StreamParser(binary, {s: items for s in range(1, 5)}, readback_kinds="E")
        t0, c0 = time.perf_counter(), time.process_time()
        n = 0
        for i in range(0, len(data), 4096):
            n += len(parser.feed(data[i:i + 4096]))
        best_cpu = max(best_cpu, n / (time.process_time() - c0))
        best_wall = max(best_wall, n / (time.perf_counter() - t0))
    return best_cpu, best_wall


def emulator_rate(stations: int, seconds: float = 3.0) -> tuple[float, np.ndarray]:
    """Station 1's received rate (Hz) and each record's latency (s) from the emulator writing it to the reader
    having it (both clocks of this process: the emulator logs monotonic time, records carry time.time())."""
    t = np.arange(0.0, 10.0, 1 / 120)
    track = SensorTrack(t, {s: Poses(np.stack([0.5 + 0.1 * np.sin(t), 0.1 * np.cos(t), 0.3 + 0 * t], 1),
                                     matrix_from_euler_zyx(t, 0 * t, 0 * t)) for s in range(1, stations + 1)})
    emu = Emulator(track, busy_s=0.2)
    emu.start()
    reader = FastrakReader(emu.path, binary=True, command_gap_s=0.01)
    try:
        time.sleep(0.8)
        reader.drain_records()
        time.sleep(seconds)
        recs = [r for r in reader.drain_records() if r.station == 1]
        wall_minus_mono = time.time() - time.monotonic()
    finally:
        reader.close()
        emu.stop()
    layout = Layout((2, 11, 1), True)
    sent_at = {data: t for t, _, data, ok in emu.sent_log if ok}
    latency = np.array([r.arrival_s - wall_minus_mono - sent_at[layout.encode(r.station, r.status, r.values)]
                        for r in recs])
    return (len(recs) - 1) / (recs[-1].arrival_s - recs[0].arrival_s), latency


def main() -> None:
    path = os.environ.get("ARMNET_FASTRAK_CAPTURE")
    ascii_data = open(path, "rb").read() if path and os.path.exists(path) else synthetic_stream(CAPTURE_LIST, False)
    cpu, wall = parse_rate(ascii_data, CAPTURE_LIST, False)
    print(f"parse_records_per_s={cpu:.0f}")
    print(f"parse_records_per_wall_s={wall:.0f}")
    cpu, wall = parse_rate(synthetic_stream((2, 11, 1), True), (2, 11, 1), True)
    print(f"parse_binary_records_per_s={cpu:.0f}")
    ratios, latencies = [], []
    for n in (1, 2, 3, 4):
        rate, latency = emulator_rate(n)
        ratios.append(rate / (120.0 / n))
        latencies.append(latency)
        print(f"emulator_rate_ratio_{n}_stations={ratios[-1]:.4f}")
    print(f"emulator_rate_ratio={max(ratios, key=lambda r: abs(r - 1.0)):.4f}")  # the worst of the four
    lat = np.concatenate(latencies) * 1000.0
    print(f"reader_latency_ms_p50={np.percentile(lat, 50):.2f}")
    print(f"reader_latency_ms_p99={np.percentile(lat, 99):.2f}")


if __name__ == "__main__":
    main()
