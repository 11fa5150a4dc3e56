"""The bake of long takes: one hour (and ten minutes) of four-station capture at 30 Hz per station (the emulator's
random task, tiled), baked onto a Mixamo-named rig with the shipped model, one key per scene frame. Prints:

- ``bake_1h_s``: the whole bake (open the take, device clock, frames, solve, resample, keys); target <= 5.
- ``bake_vs_key_write_ratio``: that time / writing the same number of keys with ``foreach_set`` alone; <= 6.
- ``bake_1h_peak_mb``: growth of the process's peak resident set during the bake (numpy and Blender's keys; the
  take is written by a child process); target <= 500.  ``bake_10min_s`` beside them (linear growth).
  ``ARMNET_BENCH_BAKE_HOURS`` bakes a shorter or longer take and scales the 1 h figures.

Runs in a bpy venv (``ARMNET_BPY_PYTHON`` or ``.venv-bpy45/bin/python`` beside the repository).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
from in_bpy import ensure_bpy  # noqa: E402

ensure_bpy(__file__)
import blender_ext_session as ext  # noqa: E402  (before bpy)
import bpy  # noqa: E402
import numpy as np  # noqa: E402


def make_take(path: Path, seconds: float, rate_hz: float = 30.0) -> Path:
    """A take of ``seconds`` at ``rate_hz`` per station: 60 s of the emulated random task, tiled."""
    from armnet.body import THESIS_USERS
    from armnet.motion import task_motion
    from armnet.poses import Poses, SensorTrack
    from armnet.takes import TakeLabels, write_take_from_track
    from armnet.virtual_sensors import sensor_track

    cap = sensor_track(task_motion("rand", THESIS_USERS["B"], seed=0),
                       parts=("torso", "head", "right_hand", "left_hand"))
    tr = cap.track
    t0 = np.arange(0.0, min(60.0, tr.t[-1] - tr.t[0]), 1.0 / rate_hz)
    i = np.clip(np.searchsorted(tr.t - tr.t[0], t0), 0, len(tr.t) - 1)
    reps = int(np.ceil(seconds / (len(t0) / rate_hz)))
    n = int(round(seconds * rate_hz))
    idx = np.tile(i, reps)[:n]
    stations = {s: Poses(p.pos[idx], p.rot[idx]) for s, p in tr.stations.items() if s in (1, 2, 3, 4)}
    track = SensorTrack(1000.0 + np.arange(n) / rate_hz, stations, {})
    return write_take_from_track(path, track, cap.calibration, TakeLabels("B", "rand", int(seconds)),
                                 units="in", source="bench")


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> int:
    if sys.argv[1:2] == ["--make"]:  # a child process writes the take, so its arrays do not count here
        make_take(Path(sys.argv[2]), float(sys.argv[3]))
        return 0
    ext.install(ext.extension_zip())
    from conftest import mixamo_rig

    from armnet.body import THESIS_USERS

    sess = ext.submodule("session")
    bake = ext.submodule("bake")
    rig = mixamo_rig(THESIS_USERS["B"])
    s = bpy.context.scene.armnet
    s.armature = rig
    bpy.ops.armnet.detect_bones()
    bpy.context.scene.render.fps = 30
    hours = float(os.environ.get("ARMNET_BENCH_BAKE_HOURS", "1"))
    results = {}
    rss_base = _rss_mb()
    with tempfile.TemporaryDirectory() as tmp:
        for label, seconds in (("10min", 600.0), ("1h", 3600.0 * hours)):
            path = Path(tmp) / f"B-rand-{label}.take"
            subprocess.check_call([sys.executable, "-P", __file__, "--make", str(path), str(seconds)],
                                  stdout=subprocess.DEVNULL)
            cal = bake.Calibration.from_dict(json.loads((path / "header.json").read_text())["calibration"])
            arm, solver = sess.build_solver(s, cal.measurements)
            predictor, model = sess.load_model("")
            t0 = time.perf_counter()
            out = bake.bake(bpy.context, str(path), solver, predictor, arm, f"bake-{label}")
            dt = time.perf_counter() - t0
            results[label] = (dt, _rss_mb() - rss_base)  # the 1 h take's peak is the larger
            if label == "1h":
                # the same number of keys written with foreach_set alone (the floor of any bake)
                frames, bones = out["frames"], out["pose"].bones
                n = len(frames)
                quats = np.tile(np.array([1.0, 0, 0, 0]), (n, len(bones), 1))
                root = np.zeros((n, 3))
                t1 = time.perf_counter()
                bake.write_action(bpy.context, arm, bones, quats, solver.mapping["root"], root, frames, "keys-only")
                key_s = time.perf_counter() - t1
                keys = n * (4 * len(bones) + 3)
            del out
            for a in list(bpy.data.actions):
                bpy.data.actions.remove(a)
    dt1, rss_growth = results["1h"]
    print(f"bake_model={model.replace(' ', '_')}")
    print(f"bake_1h_keys={keys}")
    print(f"bake_10min_s={results['10min'][0]:.2f}")
    print(f"bake_1h_s={dt1 / hours:.2f}")
    print(f"bake_vs_key_write_ratio={dt1 / key_s:.2f}")
    print(f"bake_1h_peak_mb={rss_growth / hours:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
