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
