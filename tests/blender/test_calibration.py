"""Calibration panel operators: per-user save/load (in the extension's user folder, never the add-on folder)
and the sit-upright initialisation from the live torso sensor."""

from __future__ import annotations

import json
import os
from pathlib import Path

import bpy
import numpy as np
import pytest
from conftest import ext, wait_frames

from armnet.body import THESIS_USERS


def test_save_and_load_user(scene, sess):
    s = scene.armnet
    s.user = "Tester"
    s.shoulder_half_width, s.upper_arm, s.forearm = 0.2, 0.31, 0.27
    s.offset_right_hand = (0.01, 0.06, -0.02)
    assert bpy.ops.armnet.save_user() == {'FINISHED'}
    path = ext.submodule("session").users_dir() / "Tester.json"  # the data folder: survives an uninstall
    assert path.is_file() and not path.is_relative_to(bpy.utils.user_resource('EXTENSIONS'))
    assert not Path(ext.submodule("session").__file__).parent.joinpath("users").exists()
    data = json.loads(path.read_text())
    assert data["calibration"]["measurements"]["upper_arm_m"] == pytest.approx(0.31)
    s.user_preset = "A"  # overwrites the measurements with user A's
    assert s.upper_arm == pytest.approx(THESIS_USERS["A"].upper_arm_m)
    s.user = "Tester"
    assert bpy.ops.armnet.load_user() == {'FINISHED'}
    assert (s.shoulder_half_width, s.upper_arm, s.forearm) == pytest.approx((0.2, 0.31, 0.27))
    assert tuple(s.offset_right_hand) == pytest.approx((0.01, 0.06, -0.02))
    s.user = "Nobody"
    with pytest.raises(RuntimeError, match="no saved calibration"):
        bpy.ops.armnet.load_user()


def test_sit_upright_initialisation(scene, sess):
    s = scene.armnet
    with pytest.raises(RuntimeError, match="connect the device first"):
        bpy.ops.armnet.calibrate_upright()
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert wait_frames(sess, 3, live=False) == 3
    s.calibrated = False
    assert bpy.ops.armnet.calibrate_upright() == {'FINISHED'}
    assert s.calibrated
    c = np.array(s.torso_correction).reshape(3, 3)
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-5)
    dev = sess.STATE.device
    # after the correction the torso part is upright: its Y axis along the transmitter's up (-Z)
    from armnet.body import part_poses

    poses = sess.frame_poses(dev.reader.latest_frame(), dev.units)
    torso = part_poses(poses, dev.calibration)["torso"]
    assert np.dot(torso.rot[0][:, 1], [0.0, 0.0, -1.0]) > 0.95
    assert dev.anchor is not None


@pytest.mark.parametrize("bad", ["../../x", "/tmp/armnet-evil", "a/b", "x\u202e"])
def test_a_user_name_cannot_write_outside_the_users_folder(scene, sess, bad):
    s = scene.armnet
    users = ext.submodule("session").users_dir()
    target = Path(os.path.normpath(users / f"{bad}.json"))  # where a naive join would write
    before = set(users.parent.rglob("*.json"))
    s.user = bad
    with pytest.raises(RuntimeError, match="user name"):
        bpy.ops.armnet.save_user()
    with pytest.raises(RuntimeError, match="user name"):
        bpy.ops.armnet.load_user()
    assert set(users.parent.rglob("*.json")) == before and not target.exists()


def test_wrist_pivot_from_a_recorded_pivot_take_sets_the_hand_offset(scene, sess):
    """Calibration → Wrist Pivot: the emulated subject rests the right forearm and waves the hand; a take of a few
    seconds (Record, Stop after) gives the right hand's offset near where the emulated sensor really sits (the
    emulator's placement, which the calibration the device reports has off by its re-attachment error); the
    running session takes it. A take of other motion is refused with the reason, and nothing changes."""
    import time

    from armnet.virtual_sensors import Placement
    from conftest import tick_wait

    s = scene.armnet
    s.last_take = ""
    with pytest.raises(RuntimeError, match="record a pivot take first"):
        bpy.ops.armnet.wrist_pivot(side="right")
    s.emulator_task = "wrist_pivot"
    s.record_seconds = 6.0
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    end = time.monotonic() + 120.0  # a safety net only: the take ends on the records' clock
    while sess.STATE.recording is not None and time.monotonic() < end:
        sess.live_tick(bpy.context)
        tick_wait(sess)
    assert sess.STATE.recording is None and s.last_take
    before = np.array(s.offset_right_hand)
    truth = Placement().offsets["right_hand"]
    assert bpy.ops.armnet.wrist_pivot(side="right") == {'FINISHED'}
    after = np.array(s.offset_right_hand)
    assert np.linalg.norm(after - truth) < 0.012 and not np.allclose(after, before)
    np.testing.assert_allclose(sess.STATE.device.calibration.offset("right_hand").offset_m, after, atol=1e-6)
    left = np.array(s.offset_left_hand)
    with pytest.raises(RuntimeError, match="left_hand"):  # the left hand rested: it did not turn about two axes
        bpy.ops.armnet.wrist_pivot(side="left")
    np.testing.assert_array_equal(np.array(s.offset_left_hand), left)
