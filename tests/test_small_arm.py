"""armnet.small_arm: the plain-float arm solve of a few rows equals the numpy batch (armnet.arms.solve_arm_on,
armnet.armspec.elbow_from_swivel) row for row, including unreachable hands, straight arms and degenerate
predictions."""

from __future__ import annotations

import numpy as np

from armnet import armspec, small_arm
from armnet.arms import solve_arm_on
from armnet.poses import Poses
from armnet.rotations import axis_angle_matrix


def _cases(n=300, seed=4):
    rng = np.random.default_rng(seed)
    s = np.array([-0.2, 0.01, 0.02])
    hand = s + rng.normal(scale=0.35, size=(n, 3))
    hand[:20] = s + rng.normal(size=(20, 3)) * 5      # far out of reach
    hand[20:30] = s + rng.normal(size=(10, 3)) * 1e-3  # folded (closer than |ua - fa|)
    hand[30] = s                                       # on the shoulder
    rot = axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, 3, n))
    pred = s + rng.normal(scale=0.3, size=(n, 3))
    pred[40:50] = s + (hand[40:50] - s) * 0.5          # along the shoulder->hand axis
    pred[50] = s                                       # no direction at all
    return s, Poses(hand, rot), pred


def test_small_rows_equal_the_batch(monkeypatch):
    s, hand, pred = _cases()
    ua, fa = 0.31, 0.26
    for ik in (True, False):
        batch = solve_arm_on(hand, s, ua, fa, pred, ik=ik)
        for k in range(len(pred)):
            one = solve_arm_on(hand[k:k + 1], s, ua, fa, pred[k:k + 1], ik=ik)
            for name in ("shoulder", "elbow", "hand", "elbow_pred", "upper_arm_rot", "forearm_rot", "hand_rot"):
                np.testing.assert_allclose(getattr(one, name)[0], getattr(batch, name)[k], atol=1e-12,
                                           err_msg=f"{name} row {k} ik={ik}")
            assert one.reachable[0] == batch.reachable[k]
    # several arms of different proportions in one small batch
    two = solve_arm_on(hand[:2], np.stack([s, s * 1.1]), np.array([ua, 0.3]), np.array([fa, 0.27]), pred[:2])
    monkeypatch.setattr(small_arm, "SMALL_ROWS", 0)
    want = solve_arm_on(hand[:2], np.stack([s, s * 1.1]), np.array([ua, 0.3]), np.array([fa, 0.27]), pred[:2])
    np.testing.assert_allclose(two.upper_arm_rot, want.upper_arm_rot, atol=1e-12)
    np.testing.assert_allclose(two.elbow, want.elbow, atol=1e-12)


def test_swivel_rows_equal_armspec():
    s, hand, _ = _cases()
    phi = np.random.default_rng(1).uniform(-np.pi, np.pi, len(hand))
    want = armspec.elbow_from_swivel(s, hand.pos, phi, 0.31, 0.26)
    got = [small_arm.elbow_from_swivel(tuple(s), tuple(h), float(p), 0.31, 0.26) for h, p in zip(hand.pos, phi)]
    np.testing.assert_allclose(np.array(got), want, atol=1e-12)


def test_shipped_model_decodes_small_rows_as_the_batch():
    from armnet.body import THESIS_USERS
    from armnet.model import load_predictor

    spec = load_predictor().spec
    assert spec.key == "swivel/v1"
    rng = np.random.default_rng(2)
    out = rng.normal(size=(9, 2))
    hand = rng.normal(scale=0.4, size=(9, 3))
    m = THESIS_USERS["C"]
    want = armspec.get_spec("swivel", 1).decode(out, hand, m)
    got = np.concatenate([spec.decode(out[k:k + 2], hand[k:k + 2], m) for k in range(0, 9, 2)])
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_quaternions_of_a_few_matrices_equal_the_batch(monkeypatch):
    from armnet import rotations

    rng = np.random.default_rng(8)
    rot = axis_angle_matrix(rng.normal(size=(400, 3)), rng.uniform(0, np.pi, 400))
    rot[:3] = np.eye(3)
    rot[3:6] = [np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]  # half turns: ties
    rot[6] = rot[7] * 1.5  # not a rotation at all: same arithmetic
    monkeypatch.setattr(rotations, "SMALL_MATRICES", 0)
    want = rotations.quaternion_from_matrix(rot)
    monkeypatch.undo()
    got = np.concatenate([rotations.quaternion_from_matrix(rot[k:k + 5]) for k in range(0, 400, 5)])
    np.testing.assert_allclose(got, want, atol=1e-15, rtol=0)
    assert rotations.quaternion_from_matrix(rot[:6].reshape(2, 3, 3, 3)).shape == (2, 3, 4)
    assert rotations.quaternion_from_matrix(rot[0]).shape == (4,)


def test_live_inputs_frame_by_frame_equal_the_batch():
    """The shipped model's inputs of one frame at a time (plain floats over its history, uneven frame times, a
    restart when time goes back) equal the batch's rows."""
    from armnet.body import THESIS_USERS
    from armnet.model import load_predictor

    pred = load_predictor()
    rng = np.random.default_rng(6)
    n = 120
    t = np.cumsum(rng.uniform(0.001, 0.06, n))
    pos = rng.normal(scale=0.3, size=(n, 3))
    rot = axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, 3, n))
    m = THESIS_USERS["D"]
    want = pred.inputs(pos, rot, m, stream="x", t=t)
    pred.reset()
    got = np.concatenate([pred.inputs(pos[k:k + 1], rot[k:k + 1], m, stream="x", t=t[k:k + 1]) for k in range(n)])
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=1e-6)
    # history kept alike: the next batch after frame-by-frame equals the next batch after a batch
    more = pred.inputs(pos[:5], rot[:5], m, stream="x", t=t[-1] + 0.03 * np.arange(1, 6))
    pred.reset()
    pred.inputs(pos, rot, m, stream="x", t=t)
    np.testing.assert_allclose(more, pred.inputs(pos[:5], rot[:5], m, stream="x", t=t[-1] + 0.03 * np.arange(1, 6)),
                               atol=1e-6)
    # times going back start afresh, as the batch does
    one = pred.inputs(pos[:1], rot[:1], m, stream="x", t=[0.0])
    pred.reset()
    np.testing.assert_allclose(one, pred.inputs(pos[:1], rot[:1], m, stream="x", t=[0.0]), atol=0)


def test_matrices_of_a_few_quaternions_equal_the_batch(monkeypatch):
    from armnet import rotations

    q = np.random.default_rng(9).normal(size=(300, 4)) * 3
    q[0] = 0.0  # no rotation at all: the same zeros
    monkeypatch.setattr(rotations, "SMALL_MATRICES", 0)
    want = rotations.matrix_from_quaternion(q)
    monkeypatch.undo()
    got = np.concatenate([rotations.matrix_from_quaternion(q[k:k + 3]) for k in range(0, 300, 3)])
    np.testing.assert_allclose(got, want, atol=1e-15, rtol=0)
    assert rotations.matrix_from_quaternion(q[0]).shape == (3, 3)


def test_mirrored_rotations_are_m_r_m():
    from armnet.ik import MIRROR, mirror_rotations

    rot = axis_angle_matrix(np.random.default_rng(1).normal(size=(50, 3)), np.linspace(0, 3, 50))
    np.testing.assert_array_equal(mirror_rotations(rot), MIRROR @ rot @ MIRROR)
    np.testing.assert_array_equal(mirror_rotations(mirror_rotations(rot)), rot)
