"""One frame solved alone (armnet.small_body, plain floats: the live path) equals its row of the batch
(armnet.rig_pose.solve_body over N frames): every field of the BodySolve, on every rig of the rig matrix with its
in-between bones at rest or posed, on rigs of the user's proportions (arms reused) and of others (solved again),
without a head sensor, with the heuristic and with the shipped temporal network."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from armnet.body import THESIS_USERS
from armnet.model import HeuristicPredictor, load_predictor
from armnet.motion import task_motion
from armnet.rig_names import detect
from armnet.rig_pose import RigSolver, rig_on_passive, solve_body
from armnet.rotations import axis_angle_matrix
from armnet.virtual_sensors import sensor_track

sys.path.insert(0, str(Path(__file__).parent))
import rig_matrix  # noqa: E402

PARTS = ("torso", "head", "right_hand", "left_hand", "right_upper_arm")
USER = THESIS_USERS["B"]


def _capture(parts=PARTS, n=9):
    cap = sensor_track(task_motion("rand", USER, seed=3), parts=parts)
    sub = np.arange(0, 6 * n, 6)
    return {s: p[sub] for s, p in cap.track.stations.items()}, cap.calibration, cap.track.t[sub]


def _assert_same(one, batch, k, atol):
    def same(a, b, what):
        np.testing.assert_allclose(a, b[k:k + 1], atol=atol, rtol=0, err_msg=what)

    r1, rb = one.rig, batch.rig
    assert r1.bones == rb.bones and r1.chain == rb.chain
    q = np.minimum(np.abs(r1.quats[0] - rb.quats[k]).max(-1), np.abs(r1.quats[0] + rb.quats[k]).max(-1))
    assert q.max() < atol, ("quats", q.max())
    same(r1.root_location, rb.root_location, "root_location")
    same(r1.pose, rb.pose, "pose")
    same(r1.origin, rb.origin, "origin")
    for d1, db, what in ((r1.targets, rb.targets, "targets"), (r1.frames, rb.frames, "frames"),
                         (r1.shoulders, rb.shoulders, "shoulders")):
        assert sorted(d1) == sorted(db), what
        for key in db:
            same(d1[key], db[key], f"{what} {key}")
    for arms1, armsb, what in ((one.arms, batch.arms, "arms"), (r1.arms, rb.arms, "rig arms")):
        assert sorted(arms1) == sorted(armsb)
        for side in armsb:
            for f in ("shoulder", "elbow", "hand", "elbow_pred", "upper_arm_rot", "forearm_rot", "hand_rot"):
                same(getattr(arms1[side], f), getattr(armsb[side], f), f"{what} {side} {f}")
            np.testing.assert_array_equal(arms1[side].reachable, armsb[side].reachable[k:k + 1])
    for d1, db, what in ((one.parts, batch.parts, "parts"), (one.torso_frame, batch.torso_frame, "torso frame")):
        assert sorted(d1) == sorted(db), what
        for key in db:
            same(d1[key].pos, db[key].pos, f"{what} {key}")
            same(d1[key].rot, db[key].rot, f"{what} {key}")
    same(one.torso.pos, batch.torso.pos, "torso")
    same(one.torso.rot, batch.torso.rot, "torso")
    assert (one.head is None) == (batch.head is None)
    if batch.head is not None:
        same(one.head.rot, batch.head.rot, "head")
    np.testing.assert_array_equal(one.anchor.rot, batch.anchor.rot)


@pytest.mark.parametrize("posed", [False, True])
@pytest.mark.parametrize("rig", sorted(rig_matrix.RIGS))
def test_one_frame_equals_its_row_on_the_rig_matrix(rig, posed):
    scale = 100.0 if rig in ("character_creator", "unreal") else 1.0
    bones, _ = rig_matrix.build(rig, USER, "A", scale, seed=len(rig))
    geom = rig_matrix.geometry(bones)
    solver = RigSolver(geom, detect(geom.names, {b[0]: b[1] for b in bones}).mapping, USER)
    sensors, cal, t = _capture()
    n = len(t)
    passive = np.broadcast_to(np.eye(4), (n, len(solver.passive_names), 4, 4)).copy()
    if posed:
        rng = np.random.default_rng(2)
        passive[:, :, :3, :3] = axis_angle_matrix(rng.normal(size=(n, len(solver.passive_names), 3)),
                                                  rng.uniform(0, 0.4, (n, len(solver.passive_names))))
        passive[:, :, :3, 3] = rng.normal(scale=0.01 * scale, size=(n, len(solver.passive_names), 3))
    batch = solve_body(solver, sensors, cal, HeuristicPredictor(), t=t, passive=passive)
    for k in range(n):
        one = solve_body(solver, {s: p[k:k + 1] for s, p in sensors.items()}, cal, HeuristicPredictor(),
                         anchor=batch.anchor, t=t[k:k + 1], passive=passive[k:k + 1])
        _assert_same(one, batch, k, 1e-9 * scale)


@pytest.mark.parametrize("rig", ["mixamo", "daz_genesis", "unreal"])
def test_the_rig_stage_again_on_a_new_in_between_pose_equals_solving_on_it(rig):
    """Live applies a frame solved before the scene's in-between pose changed with its rig stage solved again on
    the new pose (armnet.rig_pose.rig_on_passive): that equals the frame solved on the new pose from the start."""
    scale = 100.0 if rig == "unreal" else 1.0
    bones, _ = rig_matrix.build(rig, USER, "A", scale, seed=len(rig))
    geom = rig_matrix.geometry(bones)
    solver = RigSolver(geom, detect(geom.names, {b[0]: b[1] for b in bones}).mapping, USER)
    sensors, cal, t = _capture(n=4)
    p = len(solver.passive_names)
    rng = np.random.default_rng(5)
    old, new = (np.broadcast_to(np.eye(4), (1, p, 4, 4)).copy() for _ in range(2))
    new[:, :, :3, :3] = axis_angle_matrix(rng.normal(size=(1, p, 3)), rng.uniform(0.1, 0.4, (1, p)))
    batch = solve_body(solver, sensors, cal, HeuristicPredictor(), t=t, passive=new)
    for k in range(len(t)):
        frame = {s: q[k:k + 1] for s, q in sensors.items()}
        stale = solve_body(solver, frame, cal, HeuristicPredictor(), anchor=batch.anchor, t=t[k:k + 1], passive=old)
        assert np.abs(stale.rig.quats[0] - batch.rig.quats[k]).max() > 1e-3   # the old pose does differ
        _assert_same(rig_on_passive(solver, stale, new), batch, k, 1e-9 * scale)


@pytest.mark.parametrize("smoothing", [None, {"kind": "ema", "tau_s": 0.05},
                                       {"kind": "one_euro", "min_cutoff_hz": 1.0, "beta": 1.0}])
@pytest.mark.parametrize("proportions", ["user", "other"])
def test_one_frame_with_the_shipped_network_equals_its_row(proportions, smoothing):
    """The temporal network's ring buffer carried frame to frame; arms reused on a rig of the user's proportions
    (and then the very arrays), solved again on another; no head sensor; no passive bones (rest). With an output
    filter (a model file's ``smoothing``, armnet.smoothing) its state is carried frame to frame alike."""
    from test_spine import _plain_rig, _rig_of

    solver = _rig_of(USER) if proportions == "user" else _plain_rig()
    sensors, cal, t = _capture(("torso", "right_hand", "left_hand"), n=12)
    predictor = load_predictor()
    predictor.smoothing = smoothing
    for one in live_frames_equal_batch(solver, sensors, cal, predictor, t):
        if proportions == "user":
            assert one.rig.arms["left"].elbow is one.arms["left"].elbow


def live_frames_equal_batch(solver, sensors, cal, predictor, t, atol=1e-6):
    """Solve the frames as one batch, then one by one from a reset predictor (the live path); assert every frame
    equals its batch row and return the one-frame results."""
    batch = solve_body(solver, sensors, cal, predictor, t=t)
    predictor.reset()
    ones = []
    for k in range(len(t)):
        one = solve_body(solver, {s: p[k:k + 1] for s, p in sensors.items()}, cal, predictor, anchor=batch.anchor,
                         t=t[k:k + 1])
        _assert_same(one, batch, k, atol)
        ones.append(one)
    return ones


@pytest.mark.parametrize("codes", [(2, 11), (2, 5, 6, 7), (2, 4), (11,)])
def test_a_frame_of_records_equals_the_batch_of_its_poses(codes):
    """The live entry (armnet.spine.solve_frame_records: records -> plain poses -> the one-frame solve) equals
    the batch's row of the same records as sensor poses (armnet.fastrak.sensor_poses.records_to_poses)."""
    from armnet.fastrak.frames import FrameAssembler
    from armnet.fastrak.sensor_poses import records_to_poses, track_to_records
    from armnet.poses import SensorTrack
    from armnet.spine import solve_frame_records
    from test_spine import _plain_rig

    cap = sensor_track(task_motion("rand", USER, seed=4), parts=("torso", "head", "right_hand", "left_hand"))
    tr = cap.track
    sub = np.arange(0, 48, 6)
    records = track_to_records(SensorTrack(tr.t[sub], {s: p[sub] for s, p in tr.stations.items()}), "cm", codes)
    fa = FrameAssembler(tuple(sorted(tr.stations)))
    frames = [f for f in (fa.add(r) for r in records) if f is not None]
    assert len(frames) == len(sub)
    solver = _plain_rig()
    poses = [records_to_poses([f[s] for s in sorted(f)], "cm") for f in frames]
    batch = solve_body(solver, {s: type(poses[0][s])(np.concatenate([p[s].pos for p in poses]),
                                                     np.concatenate([p[s].rot for p in poses])) for s in poses[0]},
                       cap.calibration, HeuristicPredictor(), t=tr.t[sub])
    for k, f in enumerate(frames):
        one = solve_frame_records(solver, f, "cm", cap.calibration, HeuristicPredictor(), anchor=batch.anchor,
                                  t=float(tr.t[sub][k]))
        _assert_same(one, batch, k, 1e-9)
