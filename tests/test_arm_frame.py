"""The ``arm_frame`` option of the hand6d layouts: the hand rotation seen from the arm's swivel frame."""

from __future__ import annotations

import numpy as np
import pytest

from armnet import armspec
from armnet import features as feats
from armnet.body import Measurements
from armnet.rotations import axis_angle_matrix, normalize

M = Measurements(0.18, 0.30, 0.27, (-0.18, 0.0, 0.0))


def _arm_with_forearm_along_hand_y(n=200, seed=0):
    """Random reachable hands whose +Y axis runs exactly from the wrist to the elbow (a straight wrist), with the
    elbow at a known swivel."""
    rng = np.random.default_rng(seed)
    s = np.asarray(M.shoulder)
    d = normalize(rng.normal(size=(n, 3)))
    hand = s + d * rng.uniform(0.2, 0.55, (n, 1))
    phi = rng.uniform(-np.pi, np.pi, n)
    elbow = armspec.elbow_from_swivel(s, hand, phi, M.upper_arm_m, M.forearm_m)
    y = normalize(elbow - hand)
    x = normalize(np.cross(y, rng.normal(size=(n, 3))))
    rot = np.stack([x, y, np.cross(x, y)], axis=-1)
    return hand, rot, phi


def test_a_straight_wrist_gives_the_swivel_in_closed_form():
    """With the forearm along the hand's +Y axis, atan2(q.y, r.y) of the arm-frame columns is the elbow's swivel:
    the columns carry the geometry the network would otherwise have to learn."""
    hand, rot, phi = _arm_with_forearm_along_hand_y()
    cols = feats.arm_frame_columns(hand - np.asarray(M.shoulder), rot)
    got = np.arctan2(cols[:, 4], cols[:, 3])
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - phi))), 0.0, atol=1e-9)
    assert np.allclose(np.linalg.norm(cols[:, :3], axis=1), 1.0) and np.allclose(np.linalg.norm(cols[:, 3:], axis=1), 1.0)


def test_layout_sizes_and_params():
    assert feats.input_size("hand6d", 1, {"arm_frame": True}) == 16
    assert feats.input_size("hand6d-window", 1, {"arm_frame": True, "lags_s": [0.1, 0.2]}) == 16 + 18
    # the v1 files' params stay exactly as they were (no key added)
    assert feats.check_layout("hand6d-window", 1, {"lags_s": [0.1]}) == {"lags_s": [0.1]}
    assert feats.check_layout("hand6d", 1, {"arm_frame": False}) == {}
    with pytest.raises(ValueError, match="arm_frame"):
        feats.check_layout("hand6d", 1, {"arm_frame": "yes"})


def test_arm_frame_columns_follow_the_base_and_the_live_row_equals_the_batch():
    hand, rot, _ = _arm_with_forearm_along_hand_y(60, seed=1)
    t = np.cumsum(np.full(60, 1 / 30))
    plain = feats.encode("hand6d-window", 1, {"lags_s": [1 / 30, 4 / 30]}, hand, rot, M, t)
    full = feats.encode("hand6d-window", 1, {"lags_s": [1 / 30, 4 / 30], "arm_frame": True}, hand, rot, M, t)
    np.testing.assert_array_equal(full[:, :10], plain[:, :10])       # the hand6d columns first, unchanged
    np.testing.assert_array_equal(full[:, 16:], plain[:, 10:])       # velocities of the same 9 moving columns
    cols = feats.arm_frame_columns(hand - np.asarray(M.shoulder), rot)
    np.testing.assert_allclose(full[:, 10:16], cols, atol=1e-6)
    ts, base = [], []
    for i in range(60):
        ts.append(float(t[i]))
        base.append(feats.frame_features_one(hand[i].tolist(), rot[i].tolist(), list(M.shoulder), M.upper_arm_m,
                                             M.forearm_m, arm_frame=True))
        np.testing.assert_allclose(feats.window_row_one(ts, base, [1 / 30, 4 / 30]), full[i], atol=1e-6)


def test_the_columns_turn_with_the_hand_about_the_arm_axis():
    """Turning the hand about the shoulder->hand axis by a turns the elbow's swivel by a: the aligned swivel read
    from the columns moves by a too."""
    hand, rot, phi = _arm_with_forearm_along_hand_y(50, seed=2)
    rel = hand - np.asarray(M.shoulder)
    axis = normalize(rel)
    a = 0.7
    turned = axis_angle_matrix(axis, np.full(len(axis), a)) @ rot
    cols = feats.arm_frame_columns(rel, turned)
    got = np.arctan2(cols[:, 4], cols[:, 3])
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - phi - a))), 0.0, atol=1e-9)
