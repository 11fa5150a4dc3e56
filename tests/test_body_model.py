"""Property-based and worked-example tests of the body model (thesis chapter 2, appendix A)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armnet import armspec
from armnet.arms import sensor_elbows, solve_arm, solve_arms
from armnet.body import (DEFAULT_SENSOR_AXES, THESIS_TORSO_AXES, THESIS_USERS, Calibration, Measurements,
                         SensorOffset, body_in_torso_frame, elbow_from_upper_arm_sensor, part_poses, upright_correction)
from armnet.ik import forearm_frame, ik_correct, mirror_points, mirror_rotations, upper_arm_frame
from armnet.metrics import elbow_distances, error_summary
from armnet.poses import Poses
from armnet.rotations import axis_angle_matrix, matrix_from_quaternion, normalize

finite = dict(allow_nan=False, allow_infinity=False)
users = st.sampled_from(sorted(THESIS_USERS))
seeds = st.integers(0, 2**32 - 1)


def random_rotations(rng, n):
    return matrix_from_quaternion(rng.normal(size=(n, 4)))


def random_arm(rng, m: Measurements, n=64):
    """Plausible right arms: upper arm anywhere in the lower/outer hemisphere, elbow bend 0–150°."""
    d = normalize(rng.normal(size=(n, 3)) + np.array([-0.6, -0.6, 0.3]))
    elbow = m.shoulder + m.upper_arm_m * d
    bend = rng.uniform(0.0, np.radians(150), n)
    perp = normalize(np.cross(d, rng.normal(size=(n, 3))))
    fore = np.cos(bend)[:, None] * d + np.sin(bend)[:, None] * perp
    hand = elbow + m.forearm_m * fore
    return elbow, hand


def measurements_from(user, scale):
    m = THESIS_USERS[user]
    return Measurements(m.shoulder_half_width_m * scale, m.upper_arm_m * scale, m.forearm_m * scale)


@settings(max_examples=60, deadline=None)
@given(users, st.floats(0.8, 1.2, **finite), seeds)
def test_pitch_yaw_round_trip(user, scale, seed):
    m = measurements_from(user, scale)
    elbow, _ = random_arm(np.random.default_rng(seed), m)
    pitch, yaw = armspec.pitch_yaw_from_elbow(elbow)
    assert np.all(pitch <= 0) and np.all(pitch >= -np.pi)
    back = armspec.elbow_from_pitch_yaw(pitch, yaw, m.shoulder, m.upper_arm_m)
    np.testing.assert_allclose(back, elbow, atol=1e-9)
    # and through the thesis's [0,1] network encoding
    spec = armspec.get_spec("thesis-pitch-yaw", 1)
    enc = spec.encode(elbow, None, m)
    assert np.all((enc >= 0) & (enc < 1))
    np.testing.assert_allclose(spec.decode(enc, None, m), elbow, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(users, st.floats(0.8, 1.2, **finite), seeds)
def test_gathered_round_trip(user, scale, seed):
    m = measurements_from(user, scale)
    elbow, _ = random_arm(np.random.default_rng(seed), m)
    spec = armspec.get_spec("thesis-gathered", 1)
    np.testing.assert_allclose(spec.decode(spec.encode(elbow, None, m), None, m), elbow, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(users, st.floats(0.8, 1.2, **finite), seeds)
def test_swivel_round_trip(user, scale, seed):
    m = measurements_from(user, scale)
    elbow, hand = random_arm(np.random.default_rng(seed), m)
    spec = armspec.get_spec("swivel", 1)
    enc = spec.encode(elbow, hand, m)
    np.testing.assert_allclose(np.hypot(enc[:, 0], enc[:, 1]), 1.0, atol=1e-12)
    np.testing.assert_allclose(spec.decode(enc, hand, m), elbow, atol=1e-9)
    # wrap-free: swivel angle plus a full turn decodes to the same elbow
    phi = armspec.swivel_from_elbow(m.shoulder, elbow, hand)
    again = armspec.elbow_from_swivel(m.shoulder, hand, phi + 2 * np.pi, m.upper_arm_m, m.forearm_m)
    np.testing.assert_allclose(again, elbow, atol=1e-9)


@settings(max_examples=80, deadline=None)
@given(users, st.floats(0.8, 1.2, **finite), seeds, st.floats(0.0, 0.5, **finite))
def test_ik_lands_hand_and_keeps_lengths(user, scale, seed, noise_m):
    m = measurements_from(user, scale)
    rng = np.random.default_rng(seed)
    elbow, hand = random_arm(rng, m)
    pred = elbow + rng.normal(scale=noise_m + 1e-6, size=elbow.shape)  # any wrong prediction
    arm = solve_arm(Poses(hand, random_rotations(rng, len(hand))), m, pred)
    np.testing.assert_allclose(np.linalg.norm(arm.elbow - m.shoulder, axis=1), m.upper_arm_m, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(arm.hand - arm.elbow, axis=1), m.forearm_m, atol=1e-12)
    ok = arm.reachable
    assert ok.mean() > 0.9
    assert np.abs(arm.hand[ok] - hand[ok]).max() < 1e-9
    # IK keeps the predicted plane: the corrected elbow, the prediction and S->H are coplanar
    n = np.cross(pred - m.shoulder, hand - m.shoulder)
    assert np.abs(np.einsum("ij,ij->i", normalize(n), arm.elbow - m.shoulder)).max() < 1e-9
    for rot in (arm.upper_arm_rot, arm.forearm_rot):
        np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-9)


def test_ik_out_of_reach_is_clamped_never_nan():
    m = THESIS_USERS["B"]
    s = m.shoulder
    hands = np.array([s + [0, 0, 5.0], s, s + [0, -1e-4, 0], s + [-(m.upper_arm_m + m.forearm_m) * 1.01, 0, 0]])
    preds = np.array([s + [0, -0.3, 0], s + [0, -0.3, 0], s + [0, -0.3, 0], s + [-0.3, 0, 0]])
    e = ik_correct(s, preds, hands, m.upper_arm_m, m.forearm_m)
    assert np.all(np.isfinite(e))
    np.testing.assert_allclose(np.linalg.norm(e - s, axis=1), m.upper_arm_m, atol=1e-12)
    # a far hand: the arm points straight at it
    np.testing.assert_allclose(normalize(e[0] - s), [0, 0, 1], atol=1e-9)
    # a prediction exactly along S->H still gives a finite, correctly bent elbow
    straight = ik_correct(s, s + [0, 0, 0.2], s + [0, 0, 0.4], m.upper_arm_m, m.forearm_m)
    assert np.all(np.isfinite(straight))
    np.testing.assert_allclose(np.linalg.norm(s + [0, 0, 0.4] - straight), m.forearm_m, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_mirroring_twice_is_identity(seed):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(20, 3))
    r = random_rotations(rng, 20)
    np.testing.assert_allclose(mirror_points(mirror_points(p)), p)
    np.testing.assert_allclose(mirror_rotations(mirror_rotations(r)), r)
    assert np.allclose(np.linalg.det(mirror_rotations(r)), 1.0)
    assert not np.allclose(mirror_points(p), p)


class ConstantDirection:
    """A predictor that always puts the elbow straight below the shoulder (for pipeline tests)."""

    def predict_elbow(self, hand_pos, hand_rot, measurements, *, stream, t=None):
        return np.broadcast_to(measurements.shoulder + [0, -measurements.upper_arm_m, 0], hand_pos.shape).copy()

    def reset(self):
        pass


def world_body(rng, m, n):
    """A body in a world (transmitter) frame: torso pose, hands and upper-arm sensors for both arms."""
    torso = Poses(rng.normal(scale=0.5, size=(n, 3)), random_rotations(rng, n))
    parts_t = {"torso": Poses.identity(n)}
    for side, sign in (("right", 1.0), ("left", -1.0)):
        elbow, hand = random_arm(rng, m, n)
        flip = np.array([sign, 1, 1])
        parts_t[f"{side}_hand"] = Poses(hand * flip, random_rotations(rng, n))
        parts_t[f"{side}_upper_arm"] = Poses((m.shoulder + 0.5 * (elbow - m.shoulder)) * flip, random_rotations(rng, n))
    world = {k: torso.compose(v) for k, v in parts_t.items()}
    return torso, parts_t, world


@settings(max_examples=40, deadline=None)
@given(users, seeds)
def test_torso_frame_is_invariant_to_moving_the_whole_body(user, seed):
    """The thesis's reason for the torso frame: rotate and translate everything, nothing relative changes."""
    m = THESIS_USERS[user]
    rng = np.random.default_rng(seed)
    n = 16
    _, parts_t, world = world_body(rng, m, n)
    stations = {1: "torso", 2: "right_hand", 3: "left_hand", 4: "right_upper_arm", 5: "left_upper_arm"}
    offsets = {p: SensorOffset(np.eye(3), np.zeros(3)) for p in stations.values()}
    cal = Calibration(m, {k: v for k, v in stations.items()}, offsets)
    sensors = {k: world[v] for k, v in stations.items()}
    moved_by = Poses(rng.normal(size=(1, 3)).repeat(n, 0), random_rotations(rng, 1).repeat(n, 0))
    moved = {k: moved_by.compose(v) for k, v in sensors.items()}
    a = body_in_torso_frame(sensors, cal)
    b = body_in_torso_frame(moved, cal)
    for part in a:
        np.testing.assert_allclose(a[part].pos, b[part].pos, atol=1e-9)
        np.testing.assert_allclose(a[part].rot, b[part].rot, atol=1e-9)
        np.testing.assert_allclose(a[part].pos, parts_t[part].pos, atol=1e-9)
    arms_a = solve_arms(a, m, ConstantDirection())
    arms_b = solve_arms(b, m, ConstantDirection())
    for side in ("right", "left"):
        np.testing.assert_allclose(arms_a[side].elbow, arms_b[side].elbow, atol=1e-9)
    # the left arm is solved on the left
    assert np.all(arms_a["left"].shoulder[:, 0] > 0) and np.all(arms_a["right"].shoulder[:, 0] < 0)
    truth = sensor_elbows(a, m)
    for side in truth:
        np.testing.assert_allclose(np.linalg.norm(truth[side] - arms_a[side].shoulder, axis=1), m.upper_arm_m)


def test_sensor_axes_and_offsets():
    """A.3.2: a sensor's axes are swapped onto the part and the offset is applied in the part's axes."""
    m = THESIS_USERS["A"]
    # a torso sensor aligned with the transmitter (x forward, y right, z down) gives the anatomical torso
    cal = Calibration(m, {1: "torso"}, {"torso": SensorOffset(DEFAULT_SENSOR_AXES, [0, 0.1, -0.05])})
    parts = part_poses({1: Poses.identity(1)}, cal)
    np.testing.assert_allclose(parts["torso"].rot[0] @ [1, 0, 0], [0, -1, 0])  # left = -y (right) of transmitter
    np.testing.assert_allclose(parts["torso"].rot[0] @ [0, 1, 0], [0, 0, -1])  # up = -z (down)
    np.testing.assert_allclose(parts["torso"].rot[0] @ [0, 0, 1], [1, 0, 0])   # forward = +x
    # offset 0.1 up and 0.05 back in the torso's own axes
    np.testing.assert_allclose(parts["torso"].pos[0], [-0.05, 0, -0.1])
    # the thesis's own torso axis swap, X^a = X^s, Y^a = -Z^s, Z^a = Y^s
    np.testing.assert_allclose(THESIS_TORSO_AXES[:, 1], [0, 0, -1])
    np.testing.assert_allclose(THESIS_TORSO_AXES[:, 2], [0, 1, 0])
    with pytest.raises(ValueError):
        SensorOffset(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="torso"):
        Calibration(m, {1: "head"})
    with pytest.raises(ValueError, match="unknown body part"):
        Calibration(m, {1: "torso", 2: "tail"})


@settings(max_examples=40, deadline=None)
@given(seeds, st.floats(0.0, 0.6, **finite))
def test_upright_correction_makes_a_tilted_torso_upright(seed, tilt_rad):
    """A.3.1: a torso sensor mounted on a slope reads upright after the sit-upright initialisation."""
    rng = np.random.default_rng(seed)
    heading = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))  # about transmitter down
    mount = axis_angle_matrix(normalize(rng.normal(size=3)), tilt_rad)  # the sensor's slope on the chest
    upright_part = heading @ DEFAULT_SENSOR_AXES  # an upright torso facing somewhere
    sensor_initial = upright_part @ mount @ DEFAULT_SENSOR_AXES.T
    c = upright_correction(sensor_initial)
    cal = Calibration(THESIS_USERS["C"], {1: "torso"}, {"torso": SensorOffset()}, c)
    torso = part_poses({1: Poses(np.zeros((1, 3)), sensor_initial[None])}, cal)["torso"]
    np.testing.assert_allclose(torso.rot[0][:, 1], [0, 0, -1], atol=1e-9)  # Y is world up
    if tilt_rad < 0.5:
        # and its heading is kept (the forward axis of the part, made horizontal)
        assert torso.rot[0][:, 2] @ upright_part[:, 2] > 0.8
    # the correction rides with the sensor: lean the whole body 30° and the torso leans 30°
    lean = axis_angle_matrix(np.array([0.0, 1.0, 0.0]), np.radians(30))
    leaned = part_poses({1: Poses(np.zeros((1, 3)), (lean @ sensor_initial)[None])}, cal)["torso"]
    assert np.isclose(np.degrees(np.arccos(leaned.rot[0][:, 1] @ [0, 0, -1])), 30.0)


def test_figure_2_16_arm_out_to_the_side():
    """Figure 2.16: an arm held straight out to the side is pitch -90°, yaw 90° in the specification the data
    was gathered in (origin at the shoulder, yaw from Z); our translated specification gives yaw 180°."""
    for user, m in THESIS_USERS.items():
        side = np.array([[-m.shoulder_half_width_m - m.upper_arm_m, 0.0, 0.0]])
        pitch, yaw = armspec.gathered_pitch_yaw_from_elbow(side, m.shoulder)
        np.testing.assert_allclose(np.degrees([pitch[0], yaw[0]]), [-90.0, 90.0], atol=1e-9)
        pitch, yaw = armspec.pitch_yaw_from_elbow(side)
        np.testing.assert_allclose(np.degrees([pitch[0], yaw[0]]), [-90.0, 180.0], atol=1e-9)
        # and the thesis's normalised outputs: (-90 + 360)/360, 180/360
        np.testing.assert_allclose(armspec.angles_to_unit(pitch, yaw), [[0.75, 0.5]])
    # 2.5.1: the arm straight out has |H| = l_s + l_ua + l_la = max, so H^n.x is exactly 0
    m = THESIS_USERS["J"]
    hand = np.array([[-m.max_reach_m, 0.0, 0.0]])
    x = armspec.thesis_inputs(hand, np.eye(3)[None], m)
    np.testing.assert_allclose(x[0], [0.0, 0.5, 0.5, 0.0, 0.0, 0.0], atol=1e-12)


def test_elbow_plane_triangle_matches_the_thesis_formula():
    """Figure 2.18: |OE| = sqrt(l_ua^2 - (l_s sin θ)^2) + l_s cos θ with θ the angle between OA and -X."""
    m = THESIS_USERS["K"]
    rng = np.random.default_rng(3)
    d = normalize(rng.normal(size=(100, 3)) + [-1.5, -1, 0])
    e = armspec.elbow_on_ray(d, m.shoulder, m.upper_arm_m)
    cos_t = d @ [-1.0, 0, 0]
    theta = np.arccos(cos_t)
    ls, lua = m.shoulder_half_width_m, m.upper_arm_m
    oe = np.sqrt(lua**2 - (ls * np.sin(theta)) ** 2) + ls * cos_t
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), oe, atol=1e-12)


def test_yaw_does_not_wrap_for_right_arms_but_gathered_does():
    """5.3.1: the translated yaw stays away from its 0/360 limits for right-arm elbows; the gathered spec's yaw
    jumps when the upper arm sweeps across the shoulder's Z axis (reaching forward, slightly inwards)."""
    m = THESIS_USERS["A"]
    sweep = np.radians(np.linspace(-170, 170, 200))  # upper arm swinging from behind, out, forward and back
    d = np.stack([-np.sin(np.radians(60)) * np.abs(np.cos(sweep / 2)), -np.cos(np.radians(60)) * np.ones_like(sweep),
                  np.sin(sweep) * 0.3], axis=1)
    elbow = m.shoulder + m.upper_arm_m * normalize(d)
    yaw_n = armspec.get_spec("thesis-pitch-yaw", 1).encode(elbow, None, m)[:, 1]
    assert np.abs(np.diff(yaw_n)).max() < 0.05
    back = m.shoulder + m.upper_arm_m * normalize(np.array([[-0.02, -0.3, 1.0], [0.02, -0.3, 1.0]]))
    g = armspec.get_spec("thesis-gathered", 1).encode(back, None, m)[:, 1]
    assert abs(g[0] - g[1]) > 0.9


def test_forearm_roll_follows_the_hand():
    """A.4: a neutral hanging arm (palm frame = torso axes) has a forearm frame equal to the torso axes; turning
    the hand about the forearm turns the forearm frame with it."""
    elbow = np.array([[-0.2, -0.3, 0.0]])
    hand = np.array([[-0.2, -0.56, 0.0]])
    r = forearm_frame(elbow, hand, np.eye(3)[None])
    np.testing.assert_allclose(r[0], np.eye(3), atol=1e-12)
    twist = axis_angle_matrix(np.array([0.0, 1.0, 0.0]), np.radians(70))[None]
    np.testing.assert_allclose(forearm_frame(elbow, hand, twist), twist, atol=1e-12)
    # the upper arm's X is the elbow hinge: forearm forward from a hanging upper arm -> X is the torso's X
    u = upper_arm_frame(np.array([-0.2, 0, 0]), elbow, np.array([[-0.2, -0.3, 0.26]]), r)
    np.testing.assert_allclose(u[0], np.eye(3), atol=1e-12)


def test_elbow_from_upper_arm_sensor_and_error_metric():
    m = THESIS_USERS["D"]
    a = m.shoulder + np.array([[0.0, -0.1, 0.02]])
    e = elbow_from_upper_arm_sensor(a, m.shoulder, m.upper_arm_m)
    np.testing.assert_allclose(np.linalg.norm(e - m.shoulder), m.upper_arm_m)
    np.testing.assert_allclose(normalize(e - m.shoulder), normalize(a - m.shoulder))
    d = elbow_distances(np.zeros((4, 3)), np.array([[0.01, 0, 0], [0, 0.02, 0], [0, 0, 0.03], [0.04, 0, 0]]))
    s = error_summary(d)
    assert s["n"] == 4 and np.isclose(s["mean_cm"], 2.5) and np.isclose(s["median_cm"], 2.5)


def test_bad_measurements_and_specs_are_refused():
    with pytest.raises(ValueError, match="upper_arm_m"):
        Measurements(0.2, -0.3, 0.25)
    with pytest.raises(ValueError, match="unknown arm specification"):
        armspec.get_spec("pitch-yaw", 7)
    cal = Calibration(THESIS_USERS["E"], {1: "torso", 2: "right_hand"}, {"torso": SensorOffset()})
    again = Calibration.from_dict(cal.to_dict())
    assert again.stations == cal.stations and again.measurements == cal.measurements
    with pytest.raises(ValueError):
        Calibration.from_dict({"stations": {}})


def test_swivel_reference_is_smooth_wherever_a_right_hand_reaches():
    """The zero-swivel direction field has no blind spot in reach: neighbouring shoulder->hand axes get
    neighbouring references, including straight up, down, forward, sideways and across the body."""
    rng = np.random.default_rng(7)
    axes = normalize(rng.normal(size=(20000, 3)))
    axes = axes[axes @ armspec.SWIVEL_POLE > -0.9]  # all but a 25° cap behind the head, across to the left
    axes = normalize(np.vstack([axes, [[0, 1, 0], [0, -1, 0], [0, 0, 1], [-1, 0, 0], [1, 0, 0], [-1, 1, 1]]]))
    nudged = normalize(axes + rng.normal(scale=1e-4, size=axes.shape))
    r, q = armspec.swivel_basis(axes)
    r2, _ = armspec.swivel_basis(nudged)
    np.testing.assert_allclose(np.einsum("ij,ij->i", r, axes), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(axes, r), q, atol=1e-12)
    assert np.linalg.norm(r - r2, axis=1).max() < 0.05
    # at the pole, zero swivel is the elbow straight down
    r0, _ = armspec.swivel_basis(armspec.SWIVEL_POLE[None])
    assert r0[0] @ [0, -1, 0] > 0.8
