"""Failures end in a clear report (status bar / panel), never a traceback into Blender, and the take recorded
so far stays intact: the emulator's pty pulled mid-session, a garbage burst, a wrong model file, a busy port, a
device that does not answer."""

from __future__ import annotations

import os
import time

import bpy
import pytest
import serial
from conftest import mixamo_rig, tick_wait, wait_frames

from armnet.body import THESIS_USERS
from armnet.takes import open_take


def _live_recording(scene, sess):
    rig = mixamo_rig(THESIS_USERS["B"])
    scene.armnet.armature = rig
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    assert wait_frames(sess, 15) == 15
    return rig, sess.STATE.recording.path


def _tick_for(sess, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end and sess.STATE.device is not None:
        sess.live_tick(bpy.context)
        tick_wait(sess)


def test_pty_pulled_mid_session(scene, sess):
    rig, take_path = _live_recording(scene, sess)
    rows_before = sess.STATE.recording.rows
    sess.STATE.device.emulator.inject("cable", 30.0)  # unplugged for longer than the session waits
    _tick_for(sess, sess.LOST_TIMEOUT_S + 4.0)
    assert sess.STATE.device is None and sess.STATE.live is None and sess.STATE.recording is None
    level, text = sess.STATE.status
    assert level == "ERROR" and "stopped answering" in text and take_path.name in text, text
    assert not scene.armnet.live_running and not scene.armnet.recording
    take = open_take(take_path)  # default policy raises on any corruption
    assert take.complete and len(take) >= rows_before > 0


def test_garbage_burst_is_reported_and_the_session_goes_on(scene, sess):
    rig, take_path = _live_recording(scene, sess)
    sess.STATE.device.emulator.inject("garbage", 300)
    _tick_for(sess, 1.5)
    live = sess.STATE.live
    assert live is not None and sess.STATE.device is not None
    applied = live.frames_applied
    assert wait_frames(sess, 10) == 10 and live.frames_applied >= applied + 10
    assert sess.device_stats()["damaged"] > 0
    level, text = sess.STATE.status
    assert level == "WARNING" and "damaged" in text, text
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    take = open_take(take_path)
    assert take.complete and len(take) > 0
    assert set(take.rows["station"]) <= {1, 2, 3, 4}


def test_wrong_model_file(scene, sess, tmp_path):
    bad = tmp_path / "not_a_model.onnx"
    bad.write_bytes(os.urandom(2048))
    s = scene.armnet
    s.model_path = str(bad)
    with pytest.raises(RuntimeError, match="model rejected"):
        bpy.ops.armnet.check_model()
    assert sess.STATE.status[0] == "ERROR" and "not_a_model.onnx" in sess.STATE.status[1]
    # the Model panel shows why
    assert "error" in sess.model_info(s.model_path)
    # starting live with it: refused, nothing half-started
    rig = mixamo_rig(THESIS_USERS["B"])
    s.armature = rig
    bpy.ops.armnet.detect_bones()
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    with pytest.raises(RuntimeError, match="model rejected"):
        bpy.ops.armnet.live_start()
    assert sess.STATE.live is None and not s.live_running
    # switching to it mid-session keeps the running model, the live rig and the take
    s.model_path = ""
    assert bpy.ops.armnet.live_start() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    take_path = sess.STATE.recording.path
    assert wait_frames(sess, 10) == 10
    before = sess.STATE.live.predictor
    s.model_path = str(bad)
    with pytest.raises(RuntimeError, match="model rejected"):
        bpy.ops.armnet.check_model()
    assert sess.STATE.live is not None and sess.STATE.live.predictor is before
    assert wait_frames(sess, 10) == 10
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    take = open_take(take_path)
    assert take.complete and len(take) > 0


def test_busy_port(scene, sess):
    master, slave = os.openpty()
    holder = serial.Serial(os.ttyname(slave), 9600, exclusive=True)
    try:
        with pytest.raises(RuntimeError, match="busy"):
            bpy.ops.armnet.connect(port=os.ttyname(slave))
        assert sess.STATE.device is None
        assert sess.STATE.status[0] == "ERROR" and "busy" in sess.STATE.status[1]
    finally:
        holder.close()
        os.close(master)
        os.close(slave)


def test_device_not_answering(scene, sess, monkeypatch):
    master, slave = os.openpty()  # a port with nothing on the other end
    monkeypatch.setattr(sess.device, "CONNECT_TIMEOUT_DEVICE_S", 2.0)  # (30 s by default: a real unit's ^Y self-test)
    try:
        assert bpy.ops.armnet.connect(port=os.ttyname(slave)) == {'FINISHED'}
        _tick_for(sess, 5.0)
        assert sess.STATE.device is None
        level, text = sess.STATE.status
        assert level == "ERROR" and "not answering" in text, text
    finally:
        os.close(master)
        os.close(slave)
