"""Virtual sensors: the track and calibration reproduce the body through the body model; imperfections as asked."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from armnet.arms import sensor_elbows
from armnet.body import Calibration, body_in_torso_frame, elbow_from_upper_arm_sensor, part_poses
from armnet.mocap import load_bvh_body_motion, mocap_files
from armnet.poses import BodyMotion, Poses
from armnet.rotations import apply, axis_angle_matrix, rot_x, rot_y, transpose
from armnet.virtual_sensors import (FASTRAK_RATE_HZ, Imperfections, Placement, measurements_from_motion,
                                    sensor_track, with_imperfections)

PERFECT = Imperfections.none()


def synthetic_motion(n: int = 400, rate_hz: float = 60.0, seed: int = 0) -> BodyMotion:
    """A person turning and leaning while swinging both arms (world Y up), rigid bones, symmetric shoulders."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    torso_rot = rot_y(0.8 * np.sin(0.7 * t) + 0.3) @ rot_x(0.15 * np.sin(1.3 * t))
    torso_pos = np.stack([0.2 * np.sin(0.5 * t), 1.3 + 0.02 * np.sin(2 * t), 0.1 * t], axis=1)
    torso = Poses(torso_pos, torso_rot)
    head = Poses(torso_pos + apply(torso_rot, np.array([0, 0.2, 0.02])), torso_rot @ rot_x(0.2 * np.sin(t)))
    shoulder, elbow, wrist, hand = {}, {}, {}, {}
    for side, sign in (("right", -1), ("left", 1)):
        s_rel = np.array([sign * 0.19, 0, 0])
        up_dir = apply(rot_x(0.9 * np.sin(1.1 * t + sign)), np.array([sign * 0.3, -1.0, 0.2]))
        up_dir /= np.linalg.norm(up_dir, axis=1, keepdims=True)
        e_rel = s_rel + 0.31 * up_dir
        fore = apply(axis_angle_matrix(np.array([1.0, 0, 0]), -0.5 - 0.8 * (1 + np.sin(1.7 * t))), up_dir)
        w_rel = e_rel + 0.26 * fore
        shoulder[side] = torso_pos + apply(torso_rot, s_rel)
        elbow[side] = torso_pos + apply(torso_rot, e_rel)
        wrist[side] = torso_pos + apply(torso_rot, w_rel)
        twist = axis_angle_matrix(np.array([0, 1.0, 0]), rng.uniform(-1, 1) + np.sin(0.9 * t))
        hand[side] = Poses(wrist[side], torso_rot @ rot_x(-0.5 - 0.8 * (1 + np.sin(1.7 * t))) @ twist)
    return BodyMotion(t, torso, head, shoulder, elbow, wrist, hand, {"up": np.array([0, 1.0, 0])})


def test_perfect_sensors_give_back_every_part_through_the_body_model():
    motion = synthetic_motion()
    cap = sensor_track(motion, imperfections=None)
    assert len(cap.track) == len(motion) and np.allclose(cap.track.t, motion.t)
    parts = part_poses(cap.track.stations, cap.calibration)
    for name, truth in (("torso", motion.torso), ("head", motion.head), ("right_hand", motion.hand["right"]),
                        ("left_hand", motion.hand["left"])):
        world = cap.to_world(parts[name])
        np.testing.assert_allclose(world.pos, truth.pos, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(world.rot, truth.rot, atol=1e-12, err_msg=name)
    # the hand sensor's offset reaches the wrist; the sensor itself is elsewhere (in the palm)
    raw = cap.points_to_world(cap.track.stations[3].pos)
    assert np.all(np.linalg.norm(raw - motion.wrist["right"], axis=1) > 0.05)
    # the upper-arm sensors give back the elbows (thesis 2.4.3 step 2)
    m = cap.calibration.measurements
    np.testing.assert_allclose([m.shoulder_half_width_m, m.upper_arm_m, m.forearm_m], [0.19, 0.31, 0.26])
    rel = body_in_torso_frame(cap.track.stations, cap.calibration)
    for side, e in sensor_elbows(rel, m).items():
        world = cap.points_to_world(apply(parts["torso"].rot, e) + parts["torso"].pos)
        np.testing.assert_allclose(world, motion.elbow[side], atol=1e-12)


def test_transmitter_sits_behind_the_subject_in_fastrak_axes():
    motion = synthetic_motion()
    cap = sensor_track(motion)
    tx = cap.transmitter.rot[0]
    np.testing.assert_allclose(tx[:, 2], [0, -1, 0], atol=1e-12)  # +Z down
    heading = motion.torso.rot[0, :, 2] * [1, 0, 1]
    np.testing.assert_allclose(tx[:, 0], heading / np.linalg.norm(heading), atol=1e-12)  # +X forward
    np.testing.assert_allclose(np.cross(tx[:, 0], tx[:, 1]), tx[:, 2], atol=1e-12)  # right-handed, +Y right
    torso = cap.track.stations[1].pos
    assert np.all(torso[:, 0] > 0.3)  # in front of the transmitter (FASTRAK +X hemisphere)
    assert np.all(torso[:, 2] < 0)  # above it


def test_torso_sensor_is_tilted_and_the_correction_undoes_it():
    motion = synthetic_motion(n=5)
    cap = sensor_track(motion, placement=Placement(torso_tilt_rad=np.radians(25)))
    sensor = cap.track.stations[1].rot
    axes = cap.calibration.offsets["torso"].axes
    torso_tx = transpose(cap.transmitter.rot[0]) @ motion.torso.rot
    tilt = np.degrees(np.arccos((np.trace(transpose(sensor @ axes) @ torso_tx, axis1=1, axis2=2) - 1) / 2))
    np.testing.assert_allclose(tilt, 25, atol=1e-9)
    assert not np.allclose(cap.calibration.torso_correction, np.eye(3))


def test_noise_matches_the_fastrak_figures():
    motion = synthetic_motion(n=3000)
    clean = sensor_track(motion, imperfections=None)
    noisy = sensor_track(motion, imperfections=with_imperfections(
        distortion_m=0, reattach_offset_m=0, reattach_rotation_rad=0, measurement_error_m=0, resample=False), seed=5)
    for station in clean.track.stations:
        dp = noisy.track.stations[station].pos - clean.track.stations[station].pos
        np.testing.assert_allclose(np.sqrt(np.mean(dp**2, axis=0)), 0.0008, rtol=0.1)
        r = transpose(clean.track.stations[station].rot) @ noisy.track.stations[station].rot
        angle = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1))
        # per-axis 0.15 deg RMS -> rotation angle RMS 0.15 deg * sqrt(3)
        np.testing.assert_allclose(np.sqrt(np.mean(angle**2)), np.radians(0.15) * np.sqrt(3), rtol=0.1)
    assert noisy.calibration.to_dict() == clean.calibration.to_dict()


def test_room_distortion_is_smooth_and_bounded_by_two_centimetres():
    motion = synthetic_motion(n=2000)
    clean = sensor_track(motion)
    bent = sensor_track(motion, imperfections=with_imperfections(
        position_noise_m=0, orientation_noise_rad=0, reattach_offset_m=0, reattach_rotation_rad=0,
        measurement_error_m=0, resample=False), seed=2)
    for station in clean.track.stations:
        d = bent.track.stations[station].pos - clean.track.stations[station].pos
        assert np.abs(d).max() <= 0.02 + 1e-12
        assert np.abs(d).max() > 0.002  # it is there
        assert np.abs(np.diff(d, axis=0)).max() < 0.002  # smooth: adjacent 60 Hz samples barely differ
        np.testing.assert_allclose(bent.track.stations[station].rot, clean.track.stations[station].rot)


def test_reattachment_error_moves_the_calibration_not_the_sensors():
    motion = synthetic_motion(n=50)
    clean = sensor_track(motion)
    imp = with_imperfections(position_noise_m=0, orientation_noise_rad=0, distortion_m=0, reattach_rotation_rad=0,
                             measurement_error_m=0, resample=False)
    errs = []
    for seed in range(40):
        cap = sensor_track(motion, imperfections=imp, seed=seed)
        for station, poses in cap.track.stations.items():
            np.testing.assert_allclose(poses.pos, clean.track.stations[station].pos, atol=1e-12)
        for part, off in cap.calibration.offsets.items():
            errs.append(off.offset_m - clean.calibration.offsets[part].offset_m)
        # the hand recovered through the wrong offset is off the wrist by that error
        hand = cap.to_world(part_poses(cap.track.stations, cap.calibration)["right_hand"])
        err = cap.calibration.offsets["right_hand"].offset_m - clean.calibration.offsets["right_hand"].offset_m
        np.testing.assert_allclose(np.linalg.norm(hand.pos - motion.wrist["right"], axis=1), np.linalg.norm(err))
    np.testing.assert_allclose(np.std(errs), 0.01, rtol=0.15)


def test_fastrak_sampling_is_120_hz_shared_by_the_stations():
    motion = synthetic_motion(n=600, rate_hz=100.0)
    for parts in (("torso", "right_hand", "right_upper_arm", "head"), ("torso", "right_hand")):
        cap = sensor_track(motion, imperfections=with_imperfections(position_noise_m=0, orientation_noise_rad=0,
                           distortion_m=0, reattach_offset_m=0, reattach_rotation_rad=0, measurement_error_m=0),
                           parts=parts)
        np.testing.assert_allclose(np.diff(cap.track.t), len(parts) / FASTRAK_RATE_HZ)
        assert set(cap.track.stations) == set(cap.calibration.stations)
        # resampled ground truth still matches the sensors (interpolated motion, rigid sensor mounting)
        hand = cap.to_world(part_poses(cap.track.stations, cap.calibration)["right_hand"])
        np.testing.assert_allclose(hand.pos, cap.motion.wrist["right"], atol=1e-12)
        ref = np.interp(cap.track.t, motion.t, motion.wrist["right"][:, 1])
        np.testing.assert_allclose(cap.motion.wrist["right"][:, 1], ref, atol=1e-12)


def test_errors_are_repeatable_by_seed_and_calibration_survives_json():
    motion = synthetic_motion(n=100)
    a = sensor_track(motion, imperfections=Imperfections(), seed=11)
    b = sensor_track(motion, imperfections=Imperfections(), seed=11)
    c = sensor_track(motion, imperfections=Imperfections(), seed=12)
    np.testing.assert_array_equal(a.track.stations[3].pos, b.track.stations[3].pos)
    assert not np.allclose(a.track.stations[3].pos, c.track.stations[3].pos)
    restored = Calibration.from_dict(json.loads(json.dumps(a.calibration.to_dict())))
    pa = part_poses(a.track.stations, a.calibration)
    pb = part_poses(a.track.stations, restored)
    for part in pa:
        np.testing.assert_allclose(pb[part].pos, pa[part].pos, atol=1e-12)


def test_upright_calibration_straightens_a_subject_who_starts_upright():
    motion = synthetic_motion(n=200)
    motion.torso.rot[:] = rot_y(0.3)  # upright, turned
    cap = sensor_track(motion, imperfections=with_imperfections(
        position_noise_m=0, orientation_noise_rad=0, distortion_m=0, reattach_offset_m=0, reattach_rotation_rad=0,
        measurement_error_m=0, upright_calibration=True, resample=False))
    torso = cap.to_world(part_poses(cap.track.stations, cap.calibration)["torso"])
    np.testing.assert_allclose(torso.rot, motion.torso.rot, atol=1e-9)


def test_unknown_station_layouts_are_refused():
    with pytest.raises(ValueError, match="no station for parts"):
        sensor_track(synthetic_motion(n=5), parts=("torso", "right_hand"), stations={1: "torso"})


# ------------------------------------------------------------------------------------------- real mocap


def mocap_dir() -> Path:
    root = os.environ.get("ARMNET_MOCAP_DIR")
    if not root or not Path(root).is_dir():
        pytest.skip("ARMNET_MOCAP_DIR not set: real mocap tests skipped")
    return Path(root)


def test_virtual_sensors_agree_with_the_joints_on_every_mocap_file():
    files = mocap_files(mocap_dir())
    assert files
    for f in files:
        motion = load_bvh_body_motion(f.path)
        cap = sensor_track(motion)
        parts = part_poses(cap.track.stations, cap.calibration)
        rel = body_in_torso_frame(cap.track.stations, cap.calibration)
        m = cap.calibration.measurements
        assert m == measurements_from_motion(motion)
        for side, e in sensor_elbows(rel, m).items():
            hand = cap.to_world(parts[f"{side}_hand"])
            np.testing.assert_allclose(hand.pos, motion.wrist[side], atol=1e-9, err_msg=str(f.path))
            np.testing.assert_allclose(hand.rot, motion.hand[side].rot, atol=1e-9, err_msg=str(f.path))
            elbow = cap.points_to_world(apply(parts["torso"].rot, e) + parts["torso"].pos)
            err = np.linalg.norm(elbow - motion.elbow[side], axis=1)
            # CMU Daz clavicles are not animated: exact. Bandai clavicles move the shoulder off the body
            # model's fixed (-l_s, 0, 0) by up to ~2 cm.
            limit = 1e-9 if f.labels.source == "cmu" else 0.03
            assert err.max() < limit, (f.path, side, err.max())
            # with the true shoulder the upper-arm sensor gives the elbow on every rig (to the 0.01 mm by which
            # the two upper arms differ in length)
            arm = cap.to_world(parts[f"{side}_upper_arm"]).pos
            exact = elbow_from_upper_arm_sensor(arm, motion.shoulder[side], m.upper_arm_m)
            np.testing.assert_allclose(exact, motion.elbow[side], atol=1e-5, err_msg=str(f.path))  # L/R lengths
