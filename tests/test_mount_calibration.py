"""Hand-sensor mounting from the motion (armnet.mount_calibration): recovered on rigid-wrist arms, through the
calibration of a virtual capture for both hands, and by training.data for arms."""

from __future__ import annotations

import numpy as np
import pytest

from armnet import mount_calibration as mc
from armnet.body import Measurements, body_in_torso_frame
from armnet.poses import BodyMotion, Poses
from armnet.rotations import apply, axis_angle_matrix, frame_from_axes, normalize, rot_y
from armnet.virtual_sensors import sensor_track

UA, LA, HALF = 0.31, 0.26, 0.19


def rigid_arm(n: int = 600, seed: int = 0, sign: float = -1.0):
    """A right (sign -1) or left arm in the torso frame moving over a wide range, the hand frame's +Y exactly along
    wrist -> elbow (a rigid wrist) with a roll about the forearm that varies: (shoulder, elbow, wrist, hand_rot)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 60.0
    s = np.array([sign * HALF, 0.0, 0.0])
    up = normalize(np.stack([sign * (0.3 + 0.5 * np.sin(0.7 * t)), -1.0 + 0.8 * np.sin(0.5 * t + 1),
                             0.6 * np.sin(0.9 * t + rng.uniform(0, 6))], axis=1))
    e = s + UA * up
    bend = axis_angle_matrix(np.array([1.0, 0.0, 0.0]), -0.4 - 0.7 * (1 + np.sin(1.3 * t)))
    fore = apply(bend, up)
    w = e + LA * fore
    roll = normalize(np.cross(fore, apply(rot_y(np.sin(0.8 * t)), np.array([0.0, 0.0, 1.0]))))
    return t, s, e, w, frame_from_axes(e - w, roll)


def angle_deg(a, b) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(normalize(a) * normalize(b), axis=-1), -1, 1)))


def test_a_mounting_is_recovered_on_a_rigid_wrist():
    t, s, e, w, rot = rigid_arm()
    mount = axis_angle_matrix(np.array([0.3, 0.2, 0.9]), np.radians(15.0))
    seen = rot @ mount.T                      # the sensor turned by 15 degrees
    assert np.median(angle_deg(seen[:, :, 1], e - w)) > 10
    m, shift = mc.estimate_mount(w, seen, s, UA, LA)
    fixed = mc.calibrate_rotations(seen, m)
    assert np.max(angle_deg(fixed[:, :, 1], e - w)) < 0.5 and abs(shift) < 1e-3
    # the prior alone (a well-mounted sensor) is left as it is
    assert np.max(angle_deg(mc.estimate_mount(w, rot, s, UA, LA)[0][:, 1], [0, 1, 0])) < 0.5


def test_the_wrist_estimate_along_the_forearm_is_measured():
    pytest.importorskip("torch")   # the training package (not in Blender's environments)
    from training import data

    t, s, e, w, rot = rigid_arm()
    short = w + 0.02 * rot[:, :, 1]          # the sensor's wrist estimate 2 cm up the forearm
    arm = data.Arm(t, short, rot, e, s, Measurements(HALF, UA, LA, tuple(s)), {"side": "right"})
    assert abs(mc.estimate_mount(short, rot, s, UA, LA)[1] + 0.02) < 1e-3
    np.testing.assert_allclose(data.calibrate_mount(arm, wrist=True).hand_pos, w, atol=1e-3)
    np.testing.assert_allclose(data.calibrate_mount(arm).hand_pos, short)


def test_only_the_first_seconds_are_used_when_asked():
    t, s, e, w, rot = rigid_arm()
    late = t > 5.0
    seen = rot.copy()
    seen[late] = rot[late] @ axis_angle_matrix(np.array([1.0, 0, 0]), np.radians(20.0))   # remounted at 5 s
    first, _ = mc.estimate_mount(w, seen, s, UA, LA, t, seconds=4.0)
    assert np.max(angle_deg(first[:, 1], [0, 1, 0])) < 0.5
    assert np.max(angle_deg(mc.estimate_mount(w, seen, s, UA, LA)[0][:, 1], [0, 1, 0])) > 3


def test_no_usable_frame_gives_the_prior():
    m, _ = mc.estimate_mount(np.full((3, 3), np.nan), np.full((3, 3, 3), np.nan), np.zeros(3), UA, LA)
    np.testing.assert_allclose(m, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(mc.mount_rotation([0, -1.0, 0]), np.eye(3))


def body_motion() -> BodyMotion:
    """Both rigid arms on a torso that stands still (world = torso frame), BodyMotion for virtual sensors."""
    t, sr, er, wr, hr = rigid_arm(seed=1, sign=-1.0)
    _, sl, el, wl, hl = rigid_arm(seed=2, sign=1.0)
    n = len(t)
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    z = np.zeros((n, 3))
    torso, head = Poses(z, eye), Poses(z + [0, 0.2, 0], eye)
    return BodyMotion(t, torso, head, {"right": sr + z, "left": sl + z}, {"right": er, "left": el},
                      {"right": wr, "left": wl}, {"right": Poses(wr, hr), "left": Poses(wl, hl)},
                      {"up": np.array([0.0, 1.0, 0.0])})


def test_calibrate_hand_axes_removes_each_hand_sensors_mounting():
    from armnet.body import Calibration, SensorOffset

    motion = body_motion()
    cap = sensor_track(motion, parts=("torso", "right_hand", "left_hand"))
    turns = {"right_hand": axis_angle_matrix(np.array([1.0, 0.2, 0.5]), np.radians(12.0)),
             "left_hand": axis_angle_matrix(np.array([-0.3, 0.1, 1.0]), np.radians(-9.0))}
    offsets = dict(cap.calibration.offsets)   # the calibration's hand axes no longer match the sensors
    offsets.update({k: SensorOffset(offsets[k].axes @ turns[k], turns[k].T @ offsets[k].offset_m) for k in turns})
    cal = Calibration(Measurements(HALF, UA, LA), cap.calibration.stations, offsets, cap.calibration.torso_correction)
    fixed = mc.calibrate_hand_axes(cap.track.stations, cal)
    before, after = body_in_torso_frame(cap.track.stations, cal), body_in_torso_frame(cap.track.stations, fixed)
    for side in ("right", "left"):
        forearm = motion.elbow[side] - motion.wrist[side]
        assert np.median(angle_deg(before[f"{side}_hand"].rot[:, :, 1], forearm)) > 5, side
        assert np.max(angle_deg(after[f"{side}_hand"].rot[:, :, 1], forearm)) < 0.5, side
        np.testing.assert_allclose(after[f"{side}_hand"].pos, motion.wrist[side], atol=1e-9)
    with_wrist = body_in_torso_frame(cap.track.stations, mc.calibrate_hand_axes(cap.track.stations, cal, wrist=True))
    for side in ("right", "left"):
        np.testing.assert_allclose(with_wrist[f"{side}_hand"].pos, motion.wrist[side], atol=1e-3)


def test_training_arms_are_calibrated_the_same_way():
    pytest.importorskip("torch")   # the training package (not in Blender's environments)
    from training import data

    t, s, e, w, rot = rigid_arm()
    arm = data.Arm(t, w, rot @ axis_angle_matrix(np.array([0, 0, 1.0]), np.radians(-12.0)), e, s,
                   Measurements(HALF, UA, LA, tuple(s)), {"side": "right"})
    out = data.calibrate_mount(arm)
    assert out.labels["mount_calibrated"] and np.max(angle_deg(out.hand_rot[:, :, 1], e - w)) < 0.5
    copies = data.augment([arm], {"sensors": 1, "sensors_parts": ["mount"], "calibrate": True},
                          np.random.default_rng(0))
    assert copies[0].labels["mount_calibrated"] and copies[0].labels["remounted"]


def test_session_arms_remount_then_calibrate():
    pytest.importorskip("torch")   # the training package (not in Blender's environments)
    from training import data

    t, s, e, w, rot = rigid_arm()
    arm = data.Arm(t, w, rot, e, s, Measurements(HALF, UA, LA, tuple(s)), {"side": "right"})
    moved = data.session_arms([arm], {"remount": {"hand_rot_sd_deg": 10.0, "torso_rot_sd_deg": 0.0,
                                                  "hand_offset_sd_m": 0.0, "torso_offset_sd_m": 0.0}},
                              np.random.default_rng(1))[0]
    assert moved.labels["remounted"] and np.median(angle_deg(moved.hand_rot[:, :, 1], e - w)) > 2
    fixed = data.session_arms([arm], {"remount": {"hand_rot_sd_deg": 10.0, "torso_rot_sd_deg": 0.0,
                                                  "hand_offset_sd_m": 0.0, "torso_offset_sd_m": 0.0},
                                      "calibrate": True}, np.random.default_rng(1))[0]
    assert np.max(angle_deg(fixed.hand_rot[:, :, 1], e - w)) < 0.5
