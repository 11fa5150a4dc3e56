"""Recording a take during the random task (spheres vanish on contact), baking it into an action whose keys
equal the live poses, undo, and Blender's own BVH/FBX exporters on the result."""

from __future__ import annotations

import time

import bpy
import numpy as np
import pytest
from conftest import metarig, mixamo_rig, tick_wait, world

from armnet.body import THESIS_USERS
from armnet.takes import open_take


def _run_live(sess, seconds: float):
    """Tick like the timer for ``seconds``; returns every applied frame: (device time, quats, root location, bone
    names, the frame's identity (arrival time and position of its last record), device sample index)."""
    seen = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and sess.STATE.device is not None:
        if sess.live_tick(bpy.context):
            live = sess.STATE.live
            last = live.last["frame"][max(live.last["frame"])]
            seen.append((live.last["t"], live.last["quats"].copy(), live.last["root_location"].copy(),
                         live.last["bones"], (last.arrival_s, tuple(last.values[2])), live.last["index"]))
        tick_wait(sess)
    return seen


def _same_samples(live, take, frames):
    """For each live frame, the take frame made of the same device samples (matched on its last record's arrival
    time and values, which the take stores exactly), or None: so load cannot change what is compared."""
    last = take.rows[frames.rows[:, -1]]
    table = {(float(r["arrival_s"]), tuple(float(v) for v in r["pos"])): j for j, r in enumerate(last)}
    return [table.get((float(e[4][0]), tuple(float(v) for v in e[4][1]))) for e in live]


def _keyed_quat(action_fcurves, bone, frame):
    q = []
    for i in range(4):
        fc = action_fcurves[(f'pose.bones["{bone}"].rotation_quaternion', i)]
        q.append(fc.evaluate(frame))
    return np.array(q)


def _check_keys_on_scene_frames(curves, frames, scene):
    """Exactly one key per scene frame from frame_start over the take's device-time span, none duplicated."""
    fps = scene.render.fps / scene.render.fps_base
    t = frames.device_s
    n = int(np.floor((t[-1] - t[0]) * fps + 1e-6)) + 1
    for fc in curves.values():
        co = np.empty(2 * len(fc.keyframe_points), np.float32)
        fc.keyframe_points.foreach_get("co", co)
        np.testing.assert_array_equal(co[0::2], scene.frame_start + np.arange(n, dtype=np.float32))


def _compare_live_and_keys(live, take, frames, curves, scene, history_s=0.0):
    """Every live frame whose device samples are in the take and fall on a scene frame: the key there equals the
    live pose within 1e-6. With a temporal model (``history_s``) only frames whose history the live and the take
    clocks timed alike (same sample-index differences) are compared; nearly all must be."""
    fps = scene.render.fps / scene.render.fps_base
    t = frames.device_s
    match = _same_samples(live, take, frames)
    inside = [(e, j) for e, j in zip(live, match) if j is not None]
    assert len(inside) >= 0.9 * len(live), "live frames missing from the take"
    offset = np.array([e[5] - frames.index[j] for e, j in inside])
    mode = np.bincount(offset - offset.min()).argmax() + offset.min()
    live_t = np.array([e[0] for e, _ in inside])
    compared = skipped = 0
    for n, (e, j) in enumerate(inside):
        t_live, q_live, loc_live, names = e[:4]
        f = scene.frame_start + (t[j] - t[0]) * fps
        if abs(f - round(f)) > 1e-6 or t[j] - t[0] < history_s + 0.1:
            continue
        window = (live_t >= t_live - history_s - 0.05) & (live_t <= t_live)
        if np.any(offset[window] != mode):
            skipped += 1
            continue
        f = round(f)
        for b, bone in enumerate(names):
            q = _keyed_quat(curves, bone, f)
            d = min(np.abs(q - q_live[b]).max(), np.abs(q + q_live[b]).max())
            assert d < 1e-6, (bone, f, q, q_live[b])
        root = [curves[(fc_path, i)].evaluate(f) for fc_path, i in curves if fc_path.endswith(".location")]
        np.testing.assert_allclose(root, loc_live, atol=1e-6)
        compared += 1
    assert skipped <= 0.1 * (compared + skipped), (skipped, compared, offset.tolist())
    return compared


@pytest.fixture
def recorded(scene, sess):
    """A Mixamo-named rig at the user's proportions, live with the rand task scene, recorded for 8 s."""
    from conftest import ext

    compat = ext.submodule("compat")
    rig = mixamo_rig(THESIS_USERS["B"])
    s = scene.armnet
    s.armature = rig
    s.take_user, s.take_task, s.emulator_task = "B", "rand", "rand"
    s.model_path = "heuristic"  # stateless: bake and live must agree exactly frame by frame
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.build_task() == {'FINISHED'}
    spheres = [o for o in bpy.data.collections["ArmNet Task"].objects if o.get("armnet_kind") == "sphere"]
    assert len(spheres) > 20
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    take_path = sess.STATE.recording.path
    emu = sess.STATE.device.emulator
    t_start = emu.elapsed_s
    live = _run_live(sess, 8.0)
    t_end = emu.elapsed_s
    records_seen = sess.STATE.device.reader.stats.records
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    runtime_events = list(sess.STATE.task_runtime.events)  # every contact while live, in the take or before it
    return {"rig": rig, "take": take_path, "live": live, "spheres": spheres, "records_seen": records_seen,
            "runtime_events": runtime_events,
            "compat": compat, "window": (t_start, t_end), "motion_events": sess.STATE.device.capture.motion.meta["events"]}


def test_take_records_everything_and_spheres_vanish(recorded, sess):
    take = open_take(recorded["take"])
    assert take.complete and take.name == "B-rand-1"
    assert take.labels.task == "rand" and take.stations == {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"}
    assert len(take) > 100  # 8 s at 120 records/s minus start-up
    stations = take.rows["station"]
    assert set(np.unique(stations)) == {1, 2, 3, 4}
    assert np.all(np.diff(take.rows["seq"]) == 1)
    hidden = [o for o in recorded["spheres"] if o.hide_viewport]
    events = take.events  # recorded inside the take (events.jsonl), on the records' arrival clock
    assert all(take.rows["arrival_s"][0] <= e["t"] <= take.rows["arrival_s"][-1] + 0.1 for e in events), events
    assert hidden, "no sphere vanished in 8 s of the random task"
    runtime = recorded["runtime_events"]
    assert {e["object"] for e in runtime if e["kind"] == "vanish"} == {o.name for o in hidden}
    # the take holds exactly the contacts from its first record on (a frame solved before it is not the take's)
    first = take.rows["arrival_s"][0]
    assert [(e["kind"], e["object"]) for e in events] == [(e["kind"], e["object"]) for e in runtime
                                                          if e["t"] >= first]
    assert all(o.hide_render for o in hidden)
    # the emulated motion's own contacts while live ran (emulator clock, 0.3 s margins) are seen on the rig
    t0, t1 = recorded["window"]
    expected = {f"ArmNet Sphere {e['object']:03d}" for e in recorded["motion_events"]
                if e["kind"] == "vanish" and t0 + 0.3 <= e["t"] <= t1 - 0.3}
    assert expected, "the emulated motion touched no sphere in the window"
    assert len(expected & {o.name for o in hidden}) >= 0.8 * len(expected), (expected, [o.name for o in hidden])


def test_bake_keys_equal_live_poses_and_undo(recorded, sess, scene):
    rig, compat = recorded["rig"], recorded["compat"]
    scene.armnet.bake_take = str(recorded["take"])
    bpy.ops.ed.undo_push(message="before bake")
    # as from the UI: the operator's own undo step (bl_options UNDO) is pushed
    assert bpy.ops.armnet.bake('EXEC_DEFAULT', True) == {'FINISHED'}
    action = rig.animation_data.action
    assert action is not None and action.name == "B-rand-1"
    curves = {(fc.data_path, fc.array_index): fc for fc in compat.fcurves(action)}
    bones = recorded["live"][0][3]
    assert len(curves) == 4 * len(bones) + 3
    for fc in compat.fcurves(action):
        assert fc.group is not None and fc.group.name in fc.data_path
    take = open_take(recorded["take"])
    frames = take.frames([1, 2, 3, 4])
    _check_keys_on_scene_frames(curves, frames, scene)
    compared = _compare_live_and_keys(recorded["live"], take, frames, curves, scene)
    assert compared > 50
    # undo removes the bake
    name = rig.name
    bpy.ops.ed.undo()
    rig = bpy.data.objects[name]
    assert "B-rand-1" not in bpy.data.actions
    assert rig.animation_data is None or rig.animation_data.action is None


def test_baked_action_exports_to_bvh_and_fbx(recorded, sess, scene, tmp_path):
    rig = recorded["rig"]
    scene.armnet.bake_take = str(recorded["take"])
    assert bpy.ops.armnet.bake() == {'FINISHED'}
    for ob in bpy.context.view_layer.objects:
        ob.select_set(False)
    rig.select_set(True)
    bpy.context.view_layer.objects.active = rig
    start = scene.frame_start
    end = int(scene.frame_end)
    bvh = tmp_path / "take.bvh"
    assert bpy.ops.export_anim.bvh(filepath=str(bvh), frame_start=start, frame_end=end) == {'FINISHED'}
    joints = ["mixamorig:Hips", "mixamorig:Head", "mixamorig:RightForeArm", "mixamorig:RightHand",
              "mixamorig:LeftForeArm", "mixamorig:LeftHand"]
    frames = [start, (start + end) // 2, end]
    original = []
    for f in frames:
        scene.frame_set(f)
        original.append([world(rig, rig.pose.bones[j].head) for j in joints])
    assert bpy.ops.import_anim.bvh(filepath=str(bvh), global_scale=1.0, frame_start=start) == {'FINISHED'}
    imported = bpy.context.object
    assert imported is not rig and imported.type == 'ARMATURE'
    for f, orig in zip(frames, original):
        scene.frame_set(f)
        back = [world(imported, imported.pose.bones[j].head) for j in joints]
        # the same skeleton in the same pose: every distance between joints is preserved
        d0 = np.linalg.norm(np.array(orig)[:, None] - np.array(orig)[None], axis=-1)
        d1 = np.linalg.norm(np.array(back)[:, None] - np.array(back)[None], axis=-1)
        np.testing.assert_allclose(d1, d0, atol=2e-3, err_msg=f"frame {f}")
    fbx = tmp_path / "take.fbx"
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob is rig)
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.export_scene.fbx(filepath=str(fbx), use_selection=True, bake_anim=True) == {'FINISHED'}
    assert fbx.stat().st_size > 10_000


def test_bake_on_rigify_metarig_with_the_shipped_model(scene, sess, tmp_path):
    """The same on the Rigify metarig with the shipped temporal network: once the network's history window
    lies inside the take, every keyed pose equals the live one (the solver thread fed it every frame)."""
    rig = metarig()
    s = scene.armnet
    s.armature = rig
    s.model_path = ""
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    history_s = float(getattr(sess.STATE.live.predictor, "history_s", 0.0))
    assert "heuristic" not in sess.STATE.live.model_label
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    live = _run_live(sess, history_s + 3.0)
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    assert len(live) > 30
    assert bpy.ops.armnet.bake() == {'FINISHED'}
    assert rig.animation_data.action is not None
    from conftest import ext

    curves = {(fc.data_path, fc.array_index): fc for fc in ext.submodule("compat").fcurves(rig.animation_data.action)}
    take = open_take(s.bake_take)
    frames = take.frames([1, 2, 3, 4])
    _check_keys_on_scene_frames(curves, frames, scene)
    assert _compare_live_and_keys(live, take, frames, curves, scene, history_s) > 20


def test_rot_task_cylinder_grasped_carried_and_touched_onto_the_sphere(scene, sess):
    """The rot scene: five cylinders and a target sphere; the emulated subject presses the stylus switch
    (station 1, item 16, through the real serial path) as the hand closes on a cylinder, which is picked up and
    moves with the hand; its top touching the sphere makes the sphere vanish; letting go releases it."""
    rig = mixamo_rig(THESIS_USERS["B"])
    s = scene.armnet
    s.armature = rig
    s.take_task = s.emulator_task = "rot"
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.build_task() == {'FINISHED'}
    objs = bpy.data.collections["ArmNet Task"].objects
    cylinders = sorted((o for o in objs if o.get("armnet_kind") == "cylinder"), key=lambda o: o.name)
    target = next(o for o in objs if o.get("armnet_kind") == "target")
    assert len(cylinders) == 5
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    dev = sess.STATE.device
    events = dev.capture.motion.meta["events"]
    grasp = next(e for e in events if e["kind"] == "grasp")
    touch = next(e for e in events if e["kind"] == "touch" and e["t"] > grasp["t"])
    held = cylinders[grasp["object"]]
    start = np.array(held.matrix_world.translation)
    moved = 0.0
    assert not s.grasp
    end = time.monotonic() + touch["t"] + 5.0
    while time.monotonic() < end and dev.emulator.elapsed_s < touch["t"] + 0.5:
        sess.live_tick(bpy.context)
        moved = max(moved, float(np.linalg.norm(np.array(held.matrix_world.translation) - start)))
        tick_wait(sess)
    kinds = [(e["kind"], e["object"]) for e in sess.STATE.task_runtime.events]
    assert ("grasp", held.name) in kinds, kinds
    assert moved > 0.05, "the cylinder did not move"
    assert ("touch", held.name) in kinds, kinds
    assert target.hide_viewport
    assert ("release", held.name) in kinds, kinds


def test_task_scenes_rand_rot_highrot(scene, sess):
    """The three thesis scenes in front of the rig: the sphere grid, five cylinders and a target sphere, and the
    raised variant whose cylinders stand higher."""
    rig = mixamo_rig(THESIS_USERS["B"])
    s = scene.armnet
    s.armature = rig
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    heights = {}
    for task in ("rand", "rot", "highrot"):
        s.take_task = task
        assert bpy.ops.armnet.build_task() == {'FINISHED'}
        objs = list(bpy.data.collections["ArmNet Task"].objects)
        kinds = [o["armnet_kind"] for o in objs]
        if task == "rand":
            assert set(kinds) == {"sphere"} and len(kinds) > 20
            # in front of the rig (it faces -Y) and around shoulder height
            c = np.array([o.matrix_world.translation for o in objs])
            assert np.median(c[:, 1]) < 0 and 0.8 < np.median(c[:, 2]) < 1.8
        else:
            assert kinds.count("cylinder") == 5 and kinds.count("target") == 1
            heights[task] = np.mean([o.matrix_world.translation.z for o in objs if o["armnet_kind"] == "cylinder"])
    assert heights["highrot"] > heights["rot"] + 0.05
    assert len(bpy.data.collections) == 1  # rebuilt, not stacked


def test_take_from_armnet_record_without_calibration_bakes_with_the_scene_calibration(scene, sess, tmp_path):
    """``armnet record`` (no Blender, no calibration) from the emulator: the bake uses the scene's calibration and
    says so; one key per scene frame."""
    import argparse

    from armnet.commands import record as record_cli

    rig = mixamo_rig(THESIS_USERS["B"])
    s = scene.armnet
    s.armature = rig
    s.model_path = "heuristic"
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    emu, _, path = sess._start_emulator(s)
    out = tmp_path / "B-rand-7.take"
    try:
        parser = argparse.ArgumentParser()
        record_cli.add_arguments(parser)
        args = parser.parse_args(["--port", path, "--out", str(out), "--seconds", "2.0", "--items", "2,11,1",
                                  "--units", "inches"])
        assert record_cli.run(args) == 0
    finally:
        emu.stop()
    take = open_take(out)
    assert take.header["calibration"] is None
    from conftest import ext

    cal = sess.calibration_from_settings(s)
    arm, solver = sess.build_solver(s, cal.measurements)
    predictor, _ = sess.load_model("heuristic")
    result = ext.submodule("bake").bake(bpy.context, str(out), solver, predictor, arm, calibration=cal)
    assert "used the scene's" in result["report"] and "keys on scene frames" in result["report"]
    s.bake_take = str(out)
    assert bpy.ops.armnet.bake() == {'FINISHED'}
    curves = {(fc.data_path, fc.array_index): fc for fc in recorded_compat().fcurves(rig.animation_data.action)}
    _check_keys_on_scene_frames(curves, take.frames([1, 2, 3, 4]), scene)


def recorded_compat():
    from conftest import ext

    return ext.submodule("compat")


@pytest.mark.parametrize("live", [False, True])
def test_stop_after_ends_the_take_by_itself_on_the_records_clock(scene, sess, live):
    """*Stop after* (a calibration session of a fixed length): the take ends by itself, on the records' own clock,
    while connected (and live) as it stays; every record it holds is within the seconds asked for, from its first."""
    rig = mixamo_rig(THESIS_USERS["B"])
    s = scene.armnet
    s.armature = rig
    s.take_user, s.take_task = "B", "rand"
    s.model_path = "heuristic"
    s.record_seconds = 1.5
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    if live:
        assert bpy.ops.armnet.live_start() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    path = sess.STATE.recording.path
    end = time.monotonic() + 120.0  # a safety net only: the take ends on the records' clock
    while sess.STATE.recording is not None and time.monotonic() < end:
        sess.live_tick(bpy.context)
        tick_wait(sess)
    assert sess.STATE.recording is None, "the take did not end by itself"
    assert s.bake_take == str(path)  # as after Stop: the take just recorded is the one Bake offers
    assert sess.STATE.device is not None and (sess.STATE.live is not None) == live
    take = open_take(path)
    assert take.complete and len(take) > 0
    arrival = take.rows["arrival_s"]
    # the host's arrival clock (a pty): a busy machine may read a burst late, so only a loose lower bound
    assert 0.5 < arrival[-1] - arrival[0] < 1.5
    assert np.all(np.diff(take.rows["seq"]) == 1)
