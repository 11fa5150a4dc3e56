"""Undo and redo around every operator that changes scene data, driven as the UI does: each operator runs with
its own undo step (``bpy.ops.armnet.x('EXEC_DEFAULT', True)``, the UNDO flag), then ``ed.undo``/``ed.redo``. After
each, the scene shows the right state and the running session uses what the scene shows."""

from __future__ import annotations

import bpy
import numpy as np
from conftest import ext, mixamo_rig, wait_frames

from armnet.body import THESIS_USERS


def _s():
    return bpy.context.scene.armnet  # undo replaces the scene's data: never keep the old Python object


def _base(message="before"):
    assert bpy.ops.ed.undo_push(message=message) == {'FINISHED'}


def _undo():
    assert bpy.ops.ed.undo() == {'FINISHED'}


def _redo():
    assert bpy.ops.ed.redo() == {'FINISHED'}


def _session_correction(sess):
    return np.asarray(sess.STATE.device.calibration.torso_correction, float).reshape(9)


def _connected(sess):
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert wait_frames(sess, 3, live=False) >= 3


def test_sit_upright_undo_redo(scene, sess):
    _connected(sess)
    before = np.array(_s().torso_correction)
    _base()
    assert bpy.ops.armnet.calibrate_upright('EXEC_DEFAULT', True) == {'FINISHED'}
    after = np.array(_s().torso_correction)
    assert _s().calibrated and not np.allclose(after, before, atol=1e-6)
    np.testing.assert_allclose(_session_correction(sess), after, atol=1e-6)
    _undo()
    np.testing.assert_allclose(np.array(_s().torso_correction), before, atol=1e-6)
    np.testing.assert_allclose(_session_correction(sess), before, atol=1e-6)  # the session follows the scene
    _redo()
    np.testing.assert_allclose(np.array(_s().torso_correction), after, atol=1e-6)
    np.testing.assert_allclose(_session_correction(sess), after, atol=1e-6)


def test_connect_undo_redo(scene, sess):
    """Connect writes the emulated sensors' offsets into the scene; the emulator follows the scene's station map."""
    s = _s()
    s.offset_torso = (0.0, 0.0, 0.0)
    _base()
    assert bpy.ops.armnet.connect('EXEC_DEFAULT', True) == {'FINISHED'}
    emulated = tuple(_s().offset_torso)
    assert np.abs(emulated).max() > 1e-3
    assert wait_frames(sess, 2, live=False) >= 2
    assert sess.STATE.device.calibration.stations[_s().station_left_hand] == "left_hand"
    _undo()
    assert sess.STATE.device is not None, "undo does not disconnect"
    assert tuple(_s().offset_torso) == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(sess.STATE.device.calibration.offset("torso").offset_m, 0.0, atol=1e-9)
    _redo()
    np.testing.assert_allclose(_s().offset_torso, emulated, atol=1e-9)
    np.testing.assert_allclose(sess.STATE.device.calibration.offset("torso").offset_m, emulated, atol=1e-6)


def test_detect_bones_undo_redo(scene, sess):
    rig = mixamo_rig(THESIS_USERS["B"])
    _s().armature = rig
    for prop in ext.submodule("rig").ROLE_PROPS.values():  # an earlier test's mapping
        setattr(_s(), prop, "")
    _s().rig_convention = ""
    _base()
    assert bpy.ops.armnet.detect_bones('EXEC_DEFAULT', True) == {'FINISHED'}
    assert _s().bone_head == "mixamorig:Head" and _s().rig_convention
    _undo()
    assert _s().bone_head == "" and _s().rig_convention == ""
    _redo()
    assert _s().bone_head == "mixamorig:Head"


def test_start_live_undo_redo(scene, sess):
    rig = mixamo_rig(THESIS_USERS["B"])
    name = rig.name
    rig.scale = (2.0, 2.0, 2.0)   # a rig at twice the user's size, scaled to the user by Start Live
    s = _s()
    s.armature = rig
    s.rig_scaling = 'USER'
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    _connected(sess)
    _base()
    assert bpy.ops.armnet.live_start('EXEC_DEFAULT', True) == {'FINISHED'}
    assert _s().live_running
    scaled = bpy.data.objects[name].scale[0]
    assert abs(scaled - 2.0) > 0.1
    assert wait_frames(sess, 3) == 3
    _undo()
    rig = bpy.data.objects[name]
    assert abs(rig.scale[0] - 2.0) < 1e-6
    live = sess.STATE.live
    assert live is not None and _s().live_running, "undo does not stop live"
    assert live.armature == rig, "the session is bound to the restored armature"
    bone = rig.pose.bones["mixamorig:RightForeArm"]
    bone.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
    assert wait_frames(sess, 5) == 5
    assert np.abs(np.array(bone.rotation_quaternion) - (1.0, 0.0, 0.0, 0.0)).max() > 1e-3, "live writes this rig"
    _redo()
    rig = bpy.data.objects[name]
    assert abs(rig.scale[0] - scaled) < 1e-6 and sess.STATE.live.armature == rig
    assert wait_frames(sess, 3) == 3
    assert bpy.ops.armnet.live_stop() == {'FINISHED'}
    assert not _s().live_running


def test_bake_undo_redo(scene, sess):
    rig = mixamo_rig(THESIS_USERS["B"])
    name = rig.name
    s = _s()
    s.armature = rig
    s.model_path = "heuristic"
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    _connected(sess)
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    take = sess.STATE.recording.path
    assert wait_frames(sess, 40, live=False) == 40
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    sess.disconnect()
    _s().bake_take = str(take)
    _base()
    assert bpy.ops.armnet.bake('EXEC_DEFAULT', True) == {'FINISHED'}
    assert take.stem in bpy.data.actions and bpy.data.objects[name].animation_data.action.name == take.stem
    _undo()
    assert take.stem not in bpy.data.actions
    ad = bpy.data.objects[name].animation_data
    assert ad is None or ad.action is None
    _redo()
    assert bpy.data.objects[name].animation_data.action.name == take.stem


def test_load_user_undo_redo(scene, sess):
    s = _s()
    s.user = "B"
    assert bpy.ops.armnet.save_user() == {'FINISHED'}
    saved = THESIS_USERS["B"].shoulder_half_width_m
    _connected(sess)
    _s().shoulder_half_width = 0.3
    _base()
    assert bpy.ops.armnet.load_user('EXEC_DEFAULT', True) == {'FINISHED'}
    assert abs(_s().shoulder_half_width - saved) < 1e-6
    assert abs(sess.STATE.device.calibration.measurements.shoulder_half_width_m - saved) < 1e-6
    _undo()
    assert abs(_s().shoulder_half_width - 0.3) < 1e-6
    assert abs(sess.STATE.device.calibration.measurements.shoulder_half_width_m - 0.3) < 1e-6
    _redo()
    assert abs(_s().shoulder_half_width - saved) < 1e-6
    assert abs(sess.STATE.device.calibration.measurements.shoulder_half_width_m - saved) < 1e-6


def test_operators_that_change_scene_data_push_undo_steps(addon):
    changing = ("connect", "calibrate_upright", "load_user", "detect_bones", "scale_to_user", "live_start",
                "build_task", "record_start", "record_stop", "bake")
    for name in changing:
        cls = getattr(bpy.types, f"ARMNET_OT_{name}")
        assert 'UNDO' in cls.bl_options, name
