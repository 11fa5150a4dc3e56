"""The spine (armnet.spine): a take's complete frames column-wise equal the record-by-record rule, on the device
clock; version-1 takes still open and gain device times and their stage anchor; pose resampling."""

from __future__ import annotations

import json

import numpy as np

from armnet import takes
from armnet.device_clock import CYCLE_S
from armnet.fastrak.codec import Record
from armnet.fastrak.frames import complete_frames
from armnet.fastrak.sensor_poses import records_to_poses
from armnet.poses import Poses
from armnet.spine import complete_frame_rows, resample_pose, slerp
from armnet.takes import TakeLabels, TakeWriter, open_take

STATIONS = {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"}


def _stream(n_cycles, lost=(), seed=0):
    """Records of a 4-station device, one per cycle, arriving in reads of 5 records; ``lost`` cycles missing."""
    rng = np.random.default_rng(seed)
    out = []
    for c in range(n_cycles):
        if c in lost:
            continue
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        read_end = (c // 5 + 1) * 5 * CYCLE_S + 0.002
        out.append(Record(c % 4 + 1, " ", {2: tuple(rng.uniform(-20, 20, 3)), 11: tuple(q)}, 50.0 + read_end))
    return out


def _take(tmp_path, records, name="B-rot-1", **kw):
    p = tmp_path / f"{name}.take"
    with TakeWriter(p, labels=TakeLabels.from_name(name), stations=STATIONS, units="in", output_list=[2, 11, 1],
                    **kw) as w:
        w.append(records)
    return open_take(p)


def test_take_frames_equal_the_record_rule_on_the_device_clock(tmp_path):
    lost = {9, 22, 23, 40}
    recs = _stream(400, lost)
    take = _take(tmp_path, recs)
    fr = take.frames([1, 2, 3, 4])
    want = complete_frames(recs, [1, 2, 3, 4])
    assert len(fr) == len(want) == 100 - 3
    for s in (1, 2, 3, 4):
        poses = records_to_poses([f[s] for f in want], "inches")[s]
        np.testing.assert_allclose(fr.sensors[s].pos, poses.pos, atol=1e-12)
        np.testing.assert_allclose(fr.sensors[s].rot, poses.rot, atol=1e-12)
    # each frame's time is its last record's cycle on the device clock, whatever read it arrived in
    cycles = np.array([c for c in range(400) if c not in lost])
    want_idx = [cycles[recs.index(f[4])] for f in want]
    np.testing.assert_array_equal(fr.index, want_idx)
    np.testing.assert_allclose(fr.device_s, np.asarray(want_idx) * CYCLE_S)
    assert len(np.unique(fr.device_s)) == len(fr)
    # a subset of stations, and station filtering as a reader would
    rows = complete_frame_rows(take.rows["station"], [1, 3])
    assert rows.shape[1] == 2 and np.all(take.rows["station"][rows[:, 0]] == 1)


def test_version_1_take_opens_with_its_anchor_and_device_times(tmp_path):
    recs = _stream(40)
    anchor = {"pos": [0.1, 0.2, 0.3], "rot": np.eye(3).tolist()}
    take = _take(tmp_path, recs, extra={"stage_anchor": anchor})
    hp = take.path / takes.HEADER_FILE
    h = json.loads(hp.read_text())
    h["version"] = 1
    del h["stage_anchor"]
    del h["checksum"]  # version 1 had none
    hp.write_text(json.dumps(h))
    old = open_take(take.path)
    np.testing.assert_allclose(old.stage_anchor().pos[0], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(old.device_times().index, np.arange(40))
    # version 2: a header field
    new = _take(tmp_path, recs, name="B-rot-2", stage_anchor=Poses(np.zeros((1, 3)), np.eye(3)[None]))
    assert new.header["version"] >= 2 and new.header["stage_anchor"]["pos"] == [0.0, 0.0, 0.0]
    assert _take(tmp_path, recs, name="B-rot-3").stage_anchor() is None


def test_slerp_and_resampling():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(5, 2, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    np.testing.assert_array_equal(slerp(q[0], q[1], np.zeros(2)), q[0])
    mid = slerp(q[0], -q[0], np.full(2, 0.5))  # the same rotation: stays put
    np.testing.assert_allclose(np.abs(np.sum(mid * q[0], axis=-1)), 1.0, atol=1e-12)
    half = slerp(q[0], q[1], np.full(2, 0.5))
    a = np.abs(np.sum(half * q[0], axis=-1))
    b = np.abs(np.sum(half * q[1], axis=-1))
    np.testing.assert_allclose(a, b, atol=1e-12)
    t = np.array([0.0, 1.0, 2.0, 4.0, 5.0])
    root = rng.normal(size=(5, 3))
    qq, rr = resample_pose(t, q, root, np.array([-1.0, 0.0, 2.0, 3.0, 5.0, 9.0]))
    np.testing.assert_array_equal(qq[[1, 2, 4]], q[[0, 2, 4]])
    np.testing.assert_allclose(rr[3], 0.5 * (root[2] + root[3]))
    np.testing.assert_array_equal(rr[0], root[0])
    np.testing.assert_array_equal(rr[5], root[4])


def test_keys_on_samples_take_them_and_only_the_others_are_interpolated():
    """Scene frames on the device's samples (within ON_SAMPLE of an interval, as a drifting cycle leaves them)
    take the samples as they are; a key between two samples is their slerp."""
    from armnet.spine import ON_SAMPLE

    rng = np.random.default_rng(4)
    q = rng.normal(size=(4, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = rng.normal(size=(4, 3))
    t = np.array([0.0, 1.0, 2.0, 3.0])
    near = ON_SAMPLE / 2
    qq, rr = resample_pose(t, q, root, np.array([1.0 + near, 2.0 - near, 2.25, 3.0 - 0.1]))
    np.testing.assert_array_equal(qq[:2], q[[1, 2]])
    np.testing.assert_array_equal(rr[:2], root[[1, 2]])
    np.testing.assert_allclose(qq[2], slerp(q[2], q[3], np.full(3, 0.25)), atol=1e-15)
    np.testing.assert_allclose(rr[3], 0.1 * root[2] + 0.9 * root[3], atol=1e-15)


def test_make_continuous_keeps_one_hemisphere_in_place_as_the_rig_rule():
    from armnet.rig_pose import continuous_quaternions
    from armnet.spine import make_continuous

    q = np.random.default_rng(5).normal(size=(200, 3, 4))
    want = continuous_quaternions(q)
    got = make_continuous(q)
    assert got is q
    np.testing.assert_array_equal(got, want)
    assert np.all(np.sum(got[1:] * got[:-1], axis=-1) >= 0)


def _plain_rig():
    from armnet.body import THESIS_USERS
    from armnet.rig_names import detect
    from armnet.rig_pose import RigGeometry, RigSolver

    bones = [("root", None, (0, 0, 0), (0, 0.3, 0)), ("torso", "root", (0, 0, 1.0), (0, 0.2, 1.0)),
             ("chest", "torso", (0, 0, 1.3), (0, 0.2, 1.3)), ("neck", "chest", (0, 0, 1.5), (0, 0, 1.6)),
             ("head", "neck", (0, 0, 1.6), (0, 0, 1.8))]
    for s, x in (("L", 1), ("R", -1)):
        bones += [(f"upper_arm_fk.{s}", "chest", (x * 0.18, 0, 1.45), (x * 0.46, 0, 1.45)),
                  (f"forearm_fk.{s}", f"upper_arm_fk.{s}", (x * 0.46, 0, 1.45), (x * 0.72, 0, 1.45)),
                  (f"hand_fk.{s}", f"forearm_fk.{s}", (x * 0.72, 0, 1.45), (x * 0.8, 0, 1.45))]
    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    geom = RigGeometry.from_heads_tails(names, parents, [b[2] for b in bones], [b[3] for b in bones])
    return RigSolver(geom, detect(geom.names).mapping, THESIS_USERS["B"])


def test_chunked_take_solve_equals_one_call_and_frame_by_frame(tmp_path):
    """The bake's chunked solve with the shipped temporal model equals one call for the whole take, and each
    frame solved alone (as live does, its history carried) equals its row."""
    from armnet.body import THESIS_USERS
    from armnet.model import load_predictor
    from armnet.motion import task_motion
    from armnet.spine import solve_frames, solve_take_pose
    from armnet.virtual_sensors import sensor_track

    cap = sensor_track(task_motion("rand", THESIS_USERS["B"], seed=1), parts=tuple(STATIONS.values()))
    tr = cap.track
    sub = np.arange(0, min(len(tr.t), 300), 4)
    from armnet.poses import SensorTrack

    track = SensorTrack(tr.t[sub], {s: tr.stations[s][sub] for s in STATIONS}, {})
    p = takes.write_take_from_track(tmp_path / "B-rand-1.take", track, cap.calibration, TakeLabels("B", "rand", 1))
    take = open_take(p)
    frames = take.frames()
    assert len(frames) == len(sub)
    np.testing.assert_allclose(np.diff(frames.device_s), np.diff(track.t), atol=1e-9)
    solver, predictor = _plain_rig(), load_predictor()
    cal = take.calibration()
    whole = solve_take_pose(solver, frames, cal, predictor, chunk=10_000)
    predictor.reset()
    chunked = solve_take_pose(solver, frames, cal, predictor, chunk=7)
    np.testing.assert_allclose(chunked.quats, whole.quats, atol=1e-9)
    np.testing.assert_allclose(chunked.root, whole.root, atol=1e-12)
    predictor.reset()
    from armnet.rig_pose import continuous_quaternions

    for k in range(len(frames)):
        one = solve_frames(solver, frames.slice(k, k + 1), cal, predictor, whole.anchor).rig.quats[0]
        d = np.minimum(np.abs(one - whole.quats[k]).max(axis=-1), np.abs(one + whole.quats[k]).max(axis=-1))
        assert d.max() < 1e-6, k
    assert continuous_quaternions(whole.quats).shape == whole.quats.shape


def test_window_rows_equal_the_training_features():
    """The live ring buffer's rows equal the rows training computes for the whole stream (armnet.features)."""
    from armnet.features import window_features, window_rows

    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.02, 0.05, 80))
    base = rng.normal(size=(80, 10))
    lags = [0.05, 0.1, 0.3]
    full = window_features(t, base, lags)
    for n in (1, 3, 80):
        np.testing.assert_allclose(window_rows(t, base, lags, n), full[-n:], rtol=0, atol=1e-12)


def test_window_row_one_equals_the_last_row_of_the_batch():
    """The plain-float live row (features.window_row_one) equals the last row of window_features for every history
    length, with repeated times (a zero interval) and lags reaching before the first frame."""
    from armnet.features import window_features, window_row_one

    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.02, 0.05, 30))
    t[7] = t[6]
    base = rng.normal(size=(30, 10))
    lags = [0.03, 0.1, 0.5]
    for n in (1, 2, 8, 30):
        row = window_row_one(t[:n].tolist(), base[:n].tolist(), lags)
        np.testing.assert_allclose(row, window_features(t[:n], base[:n], lags)[-1], rtol=0, atol=1e-12)


def _rig_of(user):
    """A plain rig of ``user``'s proportions (shoulders at +-l_s, the measured segment lengths), T-pose."""
    from armnet.rig_names import detect
    from armnet.rig_pose import RigGeometry, RigSolver

    ls, ua, fa, z = user.shoulder_half_width_m, user.upper_arm_m, user.forearm_m, 1.45
    bones = [("root", None, (0, 0, 0), (0, 0.3, 0)), ("torso", "root", (0, 0, 1.0), (0, 0.2, 1.0)),
             ("chest", "torso", (0, 0, 1.3), (0, 0.2, 1.3)), ("neck", "chest", (0, 0, z), (0, 0, 1.6)),
             ("head", "neck", (0, 0, 1.6), (0, 0, 1.8))]
    for s, x in (("L", 1), ("R", -1)):
        bones += [(f"upper_arm_fk.{s}", "chest", (x * ls, 0, z), (x * (ls + ua), 0, z)),
                  (f"forearm_fk.{s}", f"upper_arm_fk.{s}", (x * (ls + ua), 0, z), (x * (ls + ua + fa), 0, z)),
                  (f"hand_fk.{s}", f"forearm_fk.{s}", (x * (ls + ua + fa), 0, z), (x * (ls + ua + fa + .08), 0, z))]
    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    geom = RigGeometry.from_heads_tails(names, parents, [b[2] for b in bones], [b[3] for b in bones])
    return RigSolver(geom, detect(geom.names).mapping, user)


def test_ik_once_on_a_rig_of_the_users_proportions(tmp_path, monkeypatch):
    """On a rig of the user's proportions the rig's arms are armnet's (no second IK) and the bones equal those of
    solving the arms again on the rig; another rig's proportions are solved again."""
    from armnet.body import THESIS_USERS
    from armnet.model import HeuristicPredictor
    from armnet.motion import task_motion
    from armnet.rig_pose import RigSolver, solve_body
    from armnet.virtual_sensors import sensor_track

    user = THESIS_USERS["B"]
    cap = sensor_track(task_motion("rand", user, seed=2), parts=tuple(STATIONS.values()))
    sensors = {s: cap.track.stations[s][::7] for s in STATIONS}
    solver = _rig_of(user)
    assert solver.arms_already_on_rig(solve_body(solver, sensors, cap.calibration, HeuristicPredictor()).arms)
    once = solve_body(solver, sensors, cap.calibration, HeuristicPredictor())
    for side in ("right", "left"):
        assert once.rig.arms[side].elbow is once.arms[side].elbow
    monkeypatch.setattr(RigSolver, "arms_already_on_rig", lambda self, arms, shoulders=None: None)
    twice = solve_body(solver, sensors, cap.calibration, HeuristicPredictor(), anchor=once.anchor)
    d = np.minimum(np.abs(once.rig.quats - twice.rig.quats).max(-1), np.abs(once.rig.quats + twice.rig.quats).max(-1))
    assert d.max() < 1e-7
    np.testing.assert_allclose(once.rig.root_location, twice.rig.root_location, atol=1e-9)
    for side in ("right", "left"):
        np.testing.assert_allclose(once.rig.arms[side].hand, twice.rig.arms[side].hand, atol=1e-9)
        np.testing.assert_array_equal(once.rig.arms[side].reachable, twice.rig.arms[side].reachable)
    monkeypatch.undo()
    for k in (0, 5, 11):  # one frame (the live path, plain floats) reuses the arms too and equals its row
        one = solve_body(solver, {s: p[k:k + 1] for s, p in sensors.items()}, cap.calibration, HeuristicPredictor(),
                         anchor=once.anchor)
        assert one.rig.arms["left"].elbow is one.arms["left"].elbow
        np.testing.assert_allclose(one.rig.quats[0], once.rig.quats[k], atol=1e-12)
        np.testing.assert_array_equal(one.rig.arms["right"].reachable, once.rig.arms["right"].reachable[k:k + 1])
    other = _plain_rig()
    assert other.arms_already_on_rig(solve_body(other, sensors, cap.calibration, HeuristicPredictor()).arms) is None
