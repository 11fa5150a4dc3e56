"""The live path's cost and latency on a live emulator session (real pty, real reader, real solver thread) with a
Mixamo-named rig. Prints ``name=value`` lines:

- ``live_frame_cpu_ms_median``: CPU time of the solver thread per frame (shipped model, both arms, torso, head,
  rig pose), median; target <= 0.3 on a quiet machine. ``live_frame_cpu_ms_mean_all``: the thread's whole CPU time
  (drain, device clock, frames, solve) over the frames it solved.
- ``live_frame_cpu_ms_back_to_back``: the same frames solved again one after another on the main thread after
  the session (warm caches): what the code costs, beside what a frame costs on a thread that sleeps ~33 ms
  between frames while the rest of the machine runs (the median above, larger by the caches' refill; on a loaded
  machine several times larger: ``load_average_1min`` is printed last). ``live_solver_wakes_per_frame``: how
  often the solver thread woke per frame it solved (the reader wakes it once per complete frame: about 1).
- ``live_frame_vs_model_call_ratio``: that median / one warm onnxruntime call of the same model on one frame,
  timed in the same run; target <= 8.  ``live_frame_cpu_ms_heuristic``: the same with armnet's heuristic.
  ``live_model_call_ms_after_gap``: that call again, each after a 33 ms pause (one device frame), median: on a
  shared virtual machine the caches the call needs are refilled after such a pause whatever this thread does
  meanwhile (sleeping or spinning), so this, not the warm call, is the model's share of a live frame;
  ``live_frame_vs_model_call_after_gap_ratio``: the frame's median / that call (both at the device's spacing).
- ``record_to_result_ms_p50``: the device side's write of a frame's last record -> its solved pose ready for the
  main thread; target <= 1.0.
- ``main_tick_late_ms_p99``: lateness of 120 Hz main-thread ticks (each runs ``live_tick``) with the solver thread
  running, p99; ``main_tick_late_ratio``: that / the same with the device connected but live off, alternating in
  blocks in one run; targets <= 1.0 and <= 1.5.

Runs in a bpy venv (``ARMNET_BPY_PYTHON`` or ``.venv-bpy45/bin/python`` beside the repository).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from in_bpy import ensure_bpy  # noqa: E402

ensure_bpy(__file__)
import blender_ext_session as ext  # noqa: E402  (before bpy)
import bpy  # noqa: E402
import numpy as np  # noqa: E402

TICK_S = 1.0 / 120.0


def _instrument(sess):
    """Log, in the solver thread, each frame's CPU time and the moment its result is ready."""
    worker = sess.STATE.live.worker
    orig = worker._solve
    log = []

    def solve(frame, t, *args):
        c0 = time.thread_time()
        orig(frame, t, *args)
        log.append((time.thread_time() - c0, time.monotonic(), frame[max(frame)], frame, t))

    worker._solve = solve
    return log


def _device_writes(emu):
    """Log the emulator's writes to the pty: (monotonic time after the write, bytes written)."""
    tr = emu.transport
    taken = {}
    take, flush = tr.dev.take_output, tr._flush

    def take_output():
        taken["data"] = take()
        return taken["data"]

    log = []

    def flushed():
        flush()
        data = taken.get("data", b"")
        log.append((time.monotonic(), data[: len(data) - tr.dev.output_waiting]))

    tr.dev.take_output, tr._flush = take_output, flushed
    return log


def _count_wakes(reader) -> list:
    """Count the solver thread's waits on the reader's event (one per wake): [count]."""
    ev = reader.records_ready
    wait = ev.wait
    n = [0]

    def counted(timeout=None):
        if threading.current_thread().name == "armnet-solve":
            n[0] += 1
        return wait(timeout)

    ev.wait = counted
    return n


def _run_ticks(sess, seconds: float) -> list[float]:
    """Ticks at 120 Hz on this (main) thread, each calling live_tick; returns each tick's lateness (ms)."""
    late = []
    nxt = time.monotonic() + TICK_S
    end = nxt + seconds
    while nxt < end:
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        late.append(max(0.0, time.monotonic() - nxt) * 1e3)
        sess.live_tick(bpy.context)
        nxt += TICK_S
    return late


def _session(sess, model: str, seconds: float, wakes: list):
    s = bpy.context.scene.armnet
    s.model_path = model
    assert bpy.ops.armnet.live_start() == {'FINISHED'}, sess.STATE.status
    log = _instrument(sess)
    worker = sess.STATE.live.worker
    clk = time.pthread_getcpuclockid(worker.ident)
    c0, n0, w0 = time.clock_gettime(clk), len(log), wakes[0]
    late = _run_ticks(sess, seconds)
    frames = max(1, len(log) - n0)
    cpu_all = (time.clock_gettime(clk) - c0) / frames
    wakes_per_frame = (wakes[0] - w0) / frames
    live = sess.STATE.live
    bpy.ops.armnet.live_stop()
    return log, late, cpu_all, live, wakes_per_frame


def _back_to_back(sess, dev, live, log) -> float:
    """The session's frames solved again one after another on this thread (the predictor's history afresh):
    the median CPU time (ms) of the same work with warm caches, beside the solver thread's (a frame every ~33 ms,
    the machine's other work in between)."""
    live.predictor.reset()
    out = []
    for _, _, _, frame, t in log:
        c0 = time.thread_time()
        sess.solve_frame(dev, live, frame, t)
        out.append(time.thread_time() - c0)
    return float(np.median(out[20:])) * 1e3


def main() -> int:
    ext.install(ext.extension_zip())
    from conftest import mixamo_rig

    from armnet.body import THESIS_USERS
    from armnet.fastrak.codec import Record, StreamParser

    sess = ext.submodule("session")
    prefs = bpy.context.preferences.addons[ext.MODULE].preferences
    prefs.serial_port = "EMULATOR"
    rig = mixamo_rig(THESIS_USERS["B"])
    s = bpy.context.scene.armnet
    s.armature = rig
    bpy.ops.armnet.detect_bones()
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    dev = sess.STATE.device
    writes = _device_writes(dev.emulator)
    end = time.monotonic() + 10
    while dev.reader.setup is None and time.monotonic() < end:
        time.sleep(0.05)
        sess.live_tick(bpy.context)

    wakes = _count_wakes(dev.reader)
    log, late_on, cpu_all, live, wakes_per_frame = _session(sess, "", 8.0, wakes)
    predictor = live.predictor
    # alternate blocks: live on (solver thread running) / off (device connected, reader running)
    on, off = [], []
    for _ in range(3):
        off += _run_ticks(sess, 2.0)
        assert bpy.ops.armnet.live_start() == {'FINISHED'}
        on += _run_ticks(sess, 2.0)
        bpy.ops.armnet.live_stop()
    log_h, *_ = _session(sess, "heuristic", 4.0, wakes)
    setup = dev.reader.setup
    warm = _back_to_back(sess, dev, live, log)
    sess.shutdown()

    # one warm onnxruntime call of the same model on one frame
    x = np.zeros((1, predictor.session.get_inputs()[0].shape[1]), np.float32)
    for _ in range(50):
        predictor.run(x)
    calls = []
    for _ in range(500):
        c0 = time.thread_time()
        predictor.run(x)
        calls.append(time.thread_time() - c0)
    call_ms = float(np.median(calls)) * 1e3
    # the same call after a pause of one device frame (4 stations at 120 Hz: 33 ms), as the solver thread makes it
    gap = []
    for _ in range(65):
        time.sleep(1.0 / 30.0)
        c0 = time.thread_time()
        predictor.run(x)
        gap.append(time.thread_time() - c0)
    gap_ms = float(np.median(gap[5:])) * 1e3

    # device-side write time of each frame's last record, matched on its values
    parser = StreamParser(binary=setup.binary, layouts=setup.items)
    sent = {}
    for t, data in writes:
        for r in parser.feed(data, t):
            if isinstance(r, Record):
                sent[(r.station, r.values.get(2))] = t
    lat = [(ready - sent[(rec.station, rec.values.get(2))]) * 1e3 for _, ready, rec, _, _ in log[20:]
           if (rec.station, rec.values.get(2)) in sent]

    cpu = np.array([c for c, *_ in log[20:]]) * 1e3
    cpu_h = np.array([c for c, *_ in log_h[20:]]) * 1e3
    p99_on, p99_off = np.percentile(on, 99), np.percentile(off, 99)
    print(f"live_frame_cpu_ms_median={np.median(cpu):.3f}")
    print(f"live_frame_cpu_ms_mean_all={cpu_all * 1e3:.3f}")
    print(f"live_frame_cpu_ms_back_to_back={warm:.3f}")
    print(f"live_solver_wakes_per_frame={wakes_per_frame:.2f}")
    print(f"live_model_call_ms_median={call_ms:.3f}")
    print(f"live_frame_vs_model_call_ratio={np.median(cpu) / call_ms:.1f}")
    print(f"live_model_call_ms_after_gap={gap_ms:.3f}")
    print(f"live_frame_vs_model_call_after_gap_ratio={np.median(cpu) / gap_ms:.1f}")
    print(f"live_frame_cpu_ms_heuristic={np.median(cpu_h):.3f}")
    print(f"record_to_result_ms_p50={np.median(lat):.2f}" if lat else "record_to_result_ms_p50=nan")
    print(f"record_to_result_ms_p95={np.percentile(lat, 95):.2f}" if lat else "record_to_result_ms_p95=nan")
    print(f"main_tick_late_ms_p99={p99_on:.2f}")
    print(f"main_tick_late_ms_p99_without_solver={p99_off:.2f}")
    print(f"main_tick_late_ratio={p99_on / max(p99_off, 1e-3):.2f}")
    print(f"live_frames_measured={len(cpu)}")
    print(f"load_average_1min={os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
