"""The small things a user notices: the status line after Stop Recording, no "Running" checkbox that does nothing,
the grasp key kept from Blender while live, the serial port kept by name, a deleted live rig noticed."""

from __future__ import annotations

from types import SimpleNamespace

import bpy
import pytest
from conftest import ext, mixamo_rig, wait_frames
from test_panels import draw_all

from armnet.body import THESIS_USERS


def _live(sess, scene):
    rig = mixamo_rig(THESIS_USERS["B"])
    scene.armnet.armature = rig
    scene.armnet.model_path = "heuristic"
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert wait_frames(sess, 2, live=False) >= 2
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    assert wait_frames(sess, 2) == 2
    return rig


def test_status_after_stop_recording_names_the_saved_take(scene, sess):
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    name = sess.STATE.recording.path.name
    assert sess.STATE.status[1] == f"Recording {name}"
    assert wait_frames(sess, 10, live=False) == 10
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    level, text = sess.STATE.status
    assert level == "INFO" and text.startswith(f"Take {name} saved (") and "records" in text, text
    assert not scene.armnet.recording


def test_live_and_recording_flags_are_read_only_and_not_drawn(scene, sess):
    s = scene.armnet
    with pytest.raises(AttributeError):
        s.live_running = True
    with pytest.raises(AttributeError):
        s.recording = True
    _live(sess, scene)
    assert s.live_running and not s.recording
    log = draw_all(bpy.context)
    assert not any(e[0] == "prop" and e[2] in ("live_running", "recording") for e in log if len(e) == 3)
    assert ("operator", "armnet.live_stop") in log
    sess.stop_live()
    assert not s.live_running


def test_grasp_key_is_consumed_while_live(scene, sess):
    _live(sess, scene)
    op = bpy.types.ARMNET_OT_live_start

    def event(kind, value, **mods):
        return SimpleNamespace(type=kind, value=value, shift=mods.get("shift", False), ctrl=False, alt=False,
                               oskey=False)
    self = SimpleNamespace(_timer=None, _finish=lambda context: None)
    assert op.modal(self, bpy.context, event('G', 'PRESS')) == {'RUNNING_MODAL'}
    assert scene.armnet.grasp
    assert op.modal(self, bpy.context, event('G', 'RELEASE')) == {'RUNNING_MODAL'}
    assert not scene.armnet.grasp
    # other keys (and Shift+G) still reach Blender
    assert op.modal(self, bpy.context, event('G', 'PRESS', shift=True)) == {'PASS_THROUGH'}
    assert op.modal(self, bpy.context, event('R', 'PRESS')) == {'PASS_THROUGH'}
    assert op.modal(self, bpy.context, event('ESC', 'PRESS')) == {'FINISHED'} and sess.STATE.live is None


def test_serial_port_is_kept_by_name(addon):
    prefs = bpy.context.preferences.addons[ext.MODULE].preferences
    try:
        prefs.serial_port = "CUSTOM"
        assert prefs.port == "CUSTOM" and prefs.serial_port == "CUSTOM"
        prefs.port = "/dev/ttyARMNET-unplugged"   # chosen earlier, not present now
        assert prefs.serial_port == "/dev/ttyARMNET-unplugged" and prefs.port_name() == "/dev/ttyARMNET-unplugged"
        items = [i[0] for i in ext.submodule("props")._port_items(prefs, bpy.context)]  # what the menu lists
        assert items[0] == "EMULATOR" and items[-1] == "CUSTOM" and "/dev/ttyARMNET-unplugged" in items
        prefs.serial_port = "EMULATOR"
        assert prefs.port == "EMULATOR" and prefs.port_name() == "EMULATOR"
        # the stored value is the name itself: what the preferences file keeps
        assert prefs.bl_rna.properties["port"].type == 'STRING'
    finally:
        prefs.serial_port = "EMULATOR"


@pytest.mark.parametrize("how", ["remove", "delete_operator"])
def test_deleting_the_live_rig_stops_live_with_a_message(scene, sess, how):
    rig = _live(sess, scene)
    name = rig.name
    if how == "remove":
        bpy.data.objects.remove(rig)
    else:
        for ob in bpy.context.view_layer.objects:
            ob.select_set(ob == rig)
        bpy.context.view_layer.objects.active = rig
        with bpy.context.temp_override(selected_objects=[rig], active_object=rig):
            assert bpy.ops.object.delete() == {'FINISHED'}
    for _ in range(20):
        sess.live_tick(bpy.context)
        if sess.STATE.live is None:
            break
    assert sess.STATE.live is None
    level, text = sess.STATE.status
    assert level == "ERROR" and name in text and ("deleted" in text or "gone" in text), text
    assert sess.STATE.device is not None, "the device stays connected"
