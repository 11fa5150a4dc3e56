#!/usr/bin/env python3
"""The Blender half of the main job, headless: build the extension, install it into Blender (bpy), run a live
session through the real serial path (armnet's FASTRAK emulator on a pty -> armnet's reader thread ->
live_tick), record a take during the random task with its sphere grid, bake the take onto the rig and save
``<out>/demo.blend``. Prints frames, rates and the elbow error against the emulated upper-arm sensors.

    .venv-bpy45/bin/python -P tools/demo_blender.py --out out [--seconds 20] [--task rand]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import blender_ext_session as ext  # noqa: E402  (sets a throwaway Blender user folder before bpy)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out", help="output folder (demo.blend, the take)")
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the live session")
    ap.add_argument("--task", default="rand", choices=("rand", "rot", "highrot"))
    ap.add_argument("--user", default="B", help="thesis user (table A.1) for the emulated subject")
    ap.add_argument("--no-build", action="store_true", help="use the zip already in dist/")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)

    t_build = time.monotonic()
    if not args.no_build:
        subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--platform",
                        ext.platform_tag().replace("_", "-")], check=True)
    zip_path = ext.extension_zip(build_if_missing=not args.no_build)
    import bpy  # noqa: I001  (addon_utils exists once bpy has started)
    import addon_utils
    import numpy as np

    ext.install(zip_path)
    print(f"extension: {zip_path.name} installed into Blender {bpy.app.version_string} "
          f"({time.monotonic() - t_build:.1f} s)")
    sess = ext.submodule("session")

    # scene: the Rigify human metarig scaled to the user, a head camera, the task scene
    for ob in list(bpy.data.objects):  # the default cube, light and camera
        bpy.data.objects.remove(ob)
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    rig = bpy.context.object
    cam = bpy.data.objects.new("ArmNet Head Camera", bpy.data.cameras.new("ArmNet Head Camera"))
    bpy.context.scene.collection.objects.link(cam)
    scene = bpy.context.scene
    scene.render.fps = 30
    prefs = bpy.context.preferences.addons[ext.MODULE].preferences
    prefs.serial_port = "EMULATOR"
    prefs.takes_folder = str(out / "takes")
    s = scene.armnet
    s.user_preset = args.user
    s.armature = rig
    s.emulator_task = s.take_task = args.task
    s.take_user = args.user
    s.rig_scaling = 'USER'
    s.drive_camera, s.head_camera = True, cam

    def op(fn, **kw):
        r = fn(**kw)
        if r != {'FINISHED'}:
            raise SystemExit(f"{fn.idname_py()} -> {r}: {sess.STATE.status[1]}")

    op(bpy.ops.armnet.detect_bones)
    print(f"rig: {rig.name}, {len(rig.data.bones)} bones, mapped as {s.rig_convention}")
    op(bpy.ops.armnet.connect)
    dev = sess.STATE.device
    print(f"device: {dev.port} (emulated {args.task} task, user {args.user})")
    op(bpy.ops.armnet.build_task)
    op(bpy.ops.armnet.live_start)
    live = sess.STATE.live
    print(f"model: {live.model_label}")
    # wait for the first frame, then record
    end = time.monotonic() + 15
    while sess.STATE.device is not None and live.frames_applied == 0 and time.monotonic() < end:
        sess.live_tick(bpy.context)
        time.sleep(0.005)
    op(bpy.ops.armnet.record_start)
    take_path = sess.STATE.recording.path
    samples = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < args.seconds and sess.STATE.device is not None:
        if sess.live_tick(bpy.context):
            body = live.last["solve"]
            samples.append((body.parts, {side: arm.elbow[0] for side, arm in body.arms.items()}))
        time.sleep(0.002)
    if sess.STATE.device is None:
        raise SystemExit(f"session ended early: {sess.STATE.status[1]}")
    stats = sess.device_stats()
    elapsed = time.monotonic() - t0
    tick = np.array(live.tick_ms)
    op(bpy.ops.armnet.record_stop)
    rt = sess.STATE.task_runtime
    vanished = sum(1 for o in rt.spheres if o.hide_viewport) if rt else 0
    errors = _elbow_errors(dev, samples)
    sess.disconnect()

    from armnet.takes import open_take

    take = open_take(take_path)
    op(bpy.ops.armnet.bake)
    action = rig.animation_data.action
    compat = ext.submodule("compat")
    n_keys = sum(len(fc.keyframe_points) for fc in compat.fcurves(action))
    # show the baked animation in the saved file; unhide the task objects for viewing
    for o in (rt.spheres if rt else []):
        o.hide_viewport = o.hide_render = False
    scene.frame_set(scene.frame_start)
    blend = out / "demo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False)

    print(f"live_frames={len(samples)}")
    print(f"live_seconds={elapsed:.1f}")
    print(f"live_rate_hz={len(samples) / elapsed:.1f}")
    print(f"device_rate_hz={stats.get('rate_hz', 0.0):.1f}")
    print(f"device_records={stats.get('records', 0)} damaged={stats.get('damaged', 0)} "
          f"dropped={stats.get('dropped', 0)}")
    print(f"live_tick_ms_median={np.median(tick):.3f}")
    print(f"spheres_vanished={vanished}/{len(rt.spheres) if rt else 0}")
    print(f"take={take.name} rows={len(take)} complete={take.complete} path={take_path}")
    print(f"bake_action={action.name} frames={scene.frame_start}..{scene.frame_end} keys={n_keys}")
    for side, e in errors.items():
        print(f"elbow_error_{side}_cm_mean={100 * e.mean():.2f} median={100 * np.median(e):.2f} "
              f"rms={100 * np.sqrt((e ** 2).mean()):.2f} n={len(e)}")
    for side, e in _elbow_errors(dev, samples, baseline=True).items():
        print(f"elbow_error_{side}_cm_mean_heuristic_baseline={100 * e.mean():.2f}")
    print(f"elbow_error_cm_mean_shipped_model_held_out={_held_out_error():.2f}  (real people its recipe never saw: "
          "leave-one-performer-out, from the model's metadata; the lines above are the built-in procedural subject)")
    print(f"blend={blend}")
    return 0


def _held_out_error() -> float:
    """The shipped model's mean elbow error with IK (cm) on people it never saw, from its metadata: its recipe's
    leave-one-performer-out figure, or (older files) the held-out groups pooled (frame-weighted)."""
    from armnet.model import default_model_path, read_metadata

    errors = read_metadata(default_model_path()).get("errors", {})
    if "lopo_mean_cm" in errors:
        return float(errors["lopo_mean_cm"])
    groups = errors.get("held_out", errors).values()
    n = sum(g["with_ik"]["n"] for g in groups)
    return sum(g["with_ik"]["mean_cm"] * g["with_ik"]["n"] for g in groups) / max(n, 1)


def _elbow_errors(dev, samples, baseline: bool = False) -> dict:
    """Network elbows (after IK, torso frame) against the elbows of the emulated upper-arm sensors at the
    motion sample each live frame came from (matched on the torso and hand sensor positions). ``baseline``:
    the same frames through armnet's no-network heuristic instead, for comparison."""
    import numpy as np

    from armnet.arms import sensor_elbows, solve_arms
    from armnet.body import part_poses, torso_frame
    from armnet.model import HeuristicPredictor
    from armnet.poses import Poses

    if baseline:
        rel = {p: Poses(np.concatenate([smp[0][p].pos for smp in samples]),
                        np.concatenate([smp[0][p].rot for smp in samples])) for p in ("torso", "right_hand", "left_hand")}
        arms = solve_arms(torso_frame(rel), dev.calibration.measurements, HeuristicPredictor())
        samples = [(smp[0], {side: arms[side].elbow[i] for side in arms}) for i, smp in enumerate(samples)]

    cap = dev.capture
    cal = cap.calibration
    parts = part_poses(cap.track.stations, cal)
    key = np.concatenate([parts[p].pos for p in ("torso", "right_hand", "left_hand")], axis=1)
    truth = sensor_elbows(torso_frame(parts), cal.measurements)
    errs = {"right": [], "left": []}
    for live_parts, elbows in samples:
        q = np.concatenate([live_parts[p].pos[0] for p in ("torso", "right_hand", "left_hand")])
        i = int(np.argmin(np.sum((key - q) ** 2, axis=1)))
        for side in errs:
            errs[side].append(np.linalg.norm(elbows[side] - truth[side][i]))
    return {k: np.array(v) for k, v in errs.items() if v}


if __name__ == "__main__":
    sys.exit(main())
