"""Blender add-on speed: the live tick on the main thread and the bulk bake. Prints ``name=value`` lines.

- ``live_tick_ms_median``: median main-thread time of ``live_tick`` for ticks that applied a new frame (both
  arms, torso and head, including the bone writes), on a live emulator session through the real serial path.
  Target <= 1.0 ms.
- ``live_solve_ms_median``: the solver thread's time per frame (every frame: network, IK, rig pose), off the
  main thread; ``live_apply_ms_median``: solve and bone writes of one frame done synchronously, repeated;
  ``live_solve_heuristic_ms_median``: the same one-frame solve with armnet's heuristic instead of the network.
- ``bake_speedup_vs_keyframe_insert``: the add-on's bulk F-curve write against one ``keyframe_insert`` per key,
  same keys. Target >= 20.

Runs in a bpy venv; started from another Python it re-runs itself with ``.venv-bpy45/bin/python``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
from in_bpy import ensure_bpy  # noqa: E402

ensure_bpy(__file__)
import blender_ext_session as ext  # noqa: E402  (before bpy)
import bpy  # noqa: E402
import numpy as np  # noqa: E402


def main() -> int:
    ext.install(ext.extension_zip())
    from conftest import mixamo_rig  # the test suite's Mixamo-named rig builder

    from armnet.body import THESIS_USERS

    sess = ext.submodule("session")
    bake = ext.submodule("bake")
    prefs = bpy.context.preferences.addons[ext.MODULE].preferences
    prefs.serial_port = "EMULATOR"
    rig = mixamo_rig(THESIS_USERS["B"])
    s = bpy.context.scene.armnet
    s.armature = rig
    bpy.ops.armnet.detect_bones()
    bpy.ops.armnet.connect()
    bpy.ops.armnet.live_start()
    live = sess.STATE.live
    ticks = []
    end = time.monotonic() + 30.0
    while len(ticks) < 300 and time.monotonic() < end:
        t0 = time.perf_counter()
        applied = sess.live_tick(bpy.context)
        dt = (time.perf_counter() - t0) * 1e3
        if applied:
            ticks.append(dt)
        time.sleep(0.002)
    dev = sess.STATE.device
    frame = dev.last_frame
    solve = list(live.worker.solve_ms)
    apply = []
    for _ in range(500):
        t0 = time.perf_counter()
        sess._apply_frame(bpy.context, dev, live, frame)
        apply.append((time.perf_counter() - t0) * 1e3)
    # the same one-frame solve (armnet.rig_pose.solve_body, N=1) with the stateless heuristic: all but the network
    from armnet.model import HeuristicPredictor

    probe = sess.Live(HeuristicPredictor(), "", live.solver, live.writer, live.armature, None, anchor=live.anchor)
    solve_h = []
    for _ in range(500):
        t0 = time.perf_counter()
        sess.solve_frame(dev, probe, frame)
        solve_h.append((time.perf_counter() - t0) * 1e3)
    print(f"live_tick_ms_median={np.median(ticks[20:]):.3f}")
    print(f"live_tick_ms_p95={np.percentile(ticks[20:], 95):.3f}")
    print(f"live_solve_ms_median={np.median(solve[20:]):.3f}")
    print(f"live_apply_ms_median={np.median(apply[50:]):.3f}")
    print(f"live_solve_heuristic_ms_median={np.median(solve_h[50:]):.3f}")
    print(f"live_frames_measured={len(ticks)}")
    print(f"live_model={live.model_label.replace(' ', '_')}")

    # bake: the same keys written in bulk and with keyframe_insert
    n = int(os.environ.get("ARMNET_BENCH_BAKE_FRAMES", "400"))
    bones = live.last["bones"]
    rng = np.random.default_rng(0)
    q = rng.normal(size=(n, len(bones), 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    loc = rng.normal(scale=0.01, size=(n, 3))
    frames = 1.0 + np.arange(n) * 0.25
    sess.shutdown()
    root = s.bone_root
    t0 = time.perf_counter()
    bake.write_action(bpy.context, rig, bones, q, root, loc, frames, "bulk")
    bulk = time.perf_counter() - t0
    rig.animation_data.action = None
    qc = bake.continuous_quaternions(q, axis=0)
    t0 = time.perf_counter()
    pbs = [rig.pose.bones[b] for b in bones]
    for i, f in enumerate(frames):
        for j, pb in enumerate(pbs):
            pb.rotation_quaternion = qc[i, j].tolist()
            pb.keyframe_insert("rotation_quaternion", frame=float(f), group=pb.name)
        rig.pose.bones[root].location = loc[i].tolist()
        rig.pose.bones[root].keyframe_insert("location", frame=float(f), group=root)
    single = time.perf_counter() - t0
    print(f"bake_keys={n * (4 * len(bones) + 3)}")
    print(f"bake_bulk_s={bulk:.4f}")
    print(f"bake_keyframe_insert_s={single:.3f}")
    print(f"bake_speedup_vs_keyframe_insert={single / bulk:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
