"""Context inputs (the room's up in the torso frame, the other hand): layouts, arms through augmentation, models."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from armnet import features as feats
from armnet import ik
from armnet import model as armodel
from armnet.rotations import axis_angle_matrix
from training import data, evaluate, pipeline
from training.synthetic import synthetic_arms

WINDOW = ("hand6d-window", 1, {"lags_s": list(feats.DEFAULT_LAGS_S)})


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _arm_with_context(seed: int = 0) -> data.Arm:
    """A synthetic arm whose context follows its own bones: ``up`` the upper arm's direction (a direction in the
    torso frame), ``other_hand`` the elbow (a point in the torso frame), so every transform can be checked exactly
    against what it does to the arm itself."""
    arm = synthetic_arms(1, seed=seed, seconds=6.0)[0]
    return replace(arm, context={"up": _unit(arm.elbow - arm.shoulder), "other_hand": arm.elbow.copy()})


def test_layouts_declare_context_columns_and_refuse_unknown_names():
    assert feats.input_size("hand6d") == 10 and feats.input_size(*WINDOW) == 46  # unchanged without the key
    assert feats.input_size("hand6d", 1, {"context": ["up"]}) == 13
    assert feats.input_size("hand6d-window", 1, {"context": ["up", "other_hand"]}) == 16 + 9 * 4
    assert feats.context_names(*WINDOW) == [] and "context" not in feats.check_layout(*WINDOW)
    for bad in (["gravity"], ["up", "up"], "up"):
        with pytest.raises(ValueError, match="context"):
            feats.check_layout("hand6d", 1, {"context": bad})
    with pytest.raises(ValueError, match="thesis-6"):
        feats.check_layout("thesis-6", 1, {"context": ["up"]})


def test_encode_appends_context_after_the_hand_columns_and_lags_only_the_hand():
    arm = _arm_with_context()
    m = arm.measurements
    plain = feats.encode(*WINDOW, arm.hand_pos, arm.hand_rot, m, arm.t)
    params = dict(WINDOW[2], context=["up", "other_hand"])
    x = feats.encode("hand6d-window", 1, params, arm.hand_pos, arm.hand_rot, m, arm.t, context=arm.context)
    assert x.shape == (len(arm), 52)
    np.testing.assert_array_equal(x[:, :10], plain[:, :10])
    np.testing.assert_array_equal(x[:, 16:], plain[:, 10:])  # the lag columns differentiate the hand only
    np.testing.assert_allclose(x[:, 10:13], arm.context["up"], atol=1e-6)
    reach = m.upper_arm_m + m.forearm_m
    np.testing.assert_allclose(x[:, 13:16], (arm.context["other_hand"] - m.shoulder) / reach, atol=1e-6)
    # the per-frame layout is the window's first columns, context included (the ensemble's per-frame members)
    frame = feats.encode("hand6d", 1, {"context": ["up", "other_hand"]}, arm.hand_pos, arm.hand_rot, m,
                         context=arm.context)
    np.testing.assert_array_equal(frame, x[:, :16])
    # one frame in plain floats equals the batch
    i = 7
    one = feats.frame_features_one(arm.hand_pos[i].tolist(), arm.hand_rot[i].tolist(), m.shoulder.tolist(),
                                   m.upper_arm_m, m.forearm_m, ["up", "other_hand"],
                                   {k: v[i].tolist() for k, v in arm.context.items()})
    np.testing.assert_allclose(one, frame[i], atol=1e-6)
    with pytest.raises(ValueError, match="other_hand"):
        feats.encode("hand6d", 1, {"context": ["other_hand"]}, arm.hand_pos, arm.hand_rot, m,
                     context={"up": arm.context["up"]})
    # a layout without context ignores any context given
    np.testing.assert_array_equal(feats.encode(*WINDOW, arm.hand_pos, arm.hand_rot, m, arm.t, context=arm.context),
                                  plain)


def test_context_moves_with_the_arm_through_subset_remount_rescale_resample():
    arm = _arm_with_context()
    sub = arm.subset(slice(10, 50))
    assert all(len(v) == len(sub) == 40 for v in sub.context.values())
    np.testing.assert_array_equal(sub.context["up"], arm.context["up"][10:50])
    # remount: the torso turn rotates a direction (no offset) and moves a point like the elbow
    r = data.remount(arm, np.random.default_rng(3), torso_rot_sd_deg=20.0, torso_offset_sd_m=0.1)
    np.testing.assert_allclose(r.context["up"], _unit(r.elbow - r.shoulder), atol=1e-12)
    np.testing.assert_allclose(r.context["other_hand"], r.elbow, atol=1e-12)
    assert np.abs(r.context["up"] - arm.context["up"]).max() > 0.05  # it did turn
    # rescale: directions stay; the other hand keeps its direction from the mirrored shoulder at the new reach
    m = arm.measurements
    s = data.rescale_arm(arm, m.upper_arm_m * 1.1, m.forearm_m * 0.9, 1.05)
    np.testing.assert_array_equal(s.context["up"], arm.context["up"])
    mirror = np.array([-1.0, 1.0, 1.0])
    f = (s.measurements.upper_arm_m + s.measurements.forearm_m) / (m.upper_arm_m + m.forearm_m)
    np.testing.assert_allclose(s.context["other_hand"] - s.shoulder * mirror,
                               (arm.context["other_hand"] - arm.shoulder * mirror) * f, atol=1e-12)
    # resample: interpolated like the elbow, directions unit length again
    q = data.resample(arm, np.random.default_rng(1), rate_hz=(45.0, 45.0))
    assert all(len(v) == len(q) for v in q.context.values())
    np.testing.assert_allclose(q.context["other_hand"], q.elbow, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q.context["up"], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(q.context["up"], _unit(q.elbow - q.shoulder), atol=2e-3)
    # hand-only errors leave the context alone; the up tilt turns only the up vector, by a constant rotation
    e = data.room_error(arm, np.random.default_rng(2))
    assert e.context is arm.context or all(np.array_equal(e.context[k], arm.context[k]) for k in arm.context)
    tilted = data.tilt_up(arm, np.random.default_rng(4), 5.0)
    turn = np.linalg.lstsq(arm.context["up"], tilted.context["up"], rcond=None)[0]
    np.testing.assert_allclose(turn @ turn.T, np.eye(3), atol=1e-9)
    np.testing.assert_array_equal(tilted.context["other_hand"], arm.context["other_hand"])


def test_arms_from_motion_give_up_and_the_other_hand_in_each_arms_mirrored_frame():
    from armnet.body import THESIS_USERS
    from training.procedural import task_motion

    motion = task_motion("rot", THESIS_USERS["A"], seed=1)
    n = len(motion)
    lean = axis_angle_matrix(np.tile([1.0, 0.0, 0.0], (n, 1)), np.linspace(0.0, 0.6, n))  # the torso leans forward
    motion.torso.rot = lean @ motion.torso.rot
    right, left = data.arms_from_motion(motion, {})
    world_up = np.asarray(motion.meta.get("up", (0.0, 1.0, 0.0)), float)
    rt = np.swapaxes(motion.torso.rot, 1, 2)
    np.testing.assert_allclose(right.context["up_world"], rt @ world_up, atol=1e-12)
    np.testing.assert_allclose(right.context["up"], rt @ motion.torso.rot[0][:, 1], atol=1e-12)
    np.testing.assert_allclose(right.context["up"][0], [0.0, 1.0, 0.0], atol=1e-12)  # upright at the start
    np.testing.assert_allclose(left.context["up"], ik.mirror_points(right.context["up"]), atol=1e-12)
    # each arm's other hand is the other arm's hand, mirrored into this arm's right-arm frame
    np.testing.assert_allclose(right.context["other_hand"], ik.mirror_points(left.hand_pos), atol=1e-12)
    np.testing.assert_allclose(left.context["other_hand"], ik.mirror_points(right.hand_pos), atol=1e-12)
    assert data.with_up(right, "world").context["up"] is right.context["up_world"]
    with pytest.raises(ValueError):
        data.with_up(right, "ceiling")


def test_model_file_without_context_predicts_exactly_as_before():
    p = armodel.OnnxPredictor(armodel.default_model_path())
    assert p.context_names == [] and "context" not in p.meta["features"]["params"]
    arm = _arm_with_context()
    m = arm.measurements
    lags = p.meta["features"]["params"]["lags_s"]
    base = feats.frame_features(arm.hand_pos, arm.hand_rot, m.shoulder, m.upper_arm_m, m.forearm_m)
    before = p.decode(p.run(feats.window_features(arm.t, base, lags).astype(np.float32)).astype(float),
                      arm.hand_pos, arm.hand_rot, m)
    p.reset()
    np.testing.assert_array_equal(p.predict_elbow(arm.hand_pos, arm.hand_rot, m, t=arm.t), before)
    p.reset()
    np.testing.assert_array_equal(evaluate.run_arm(p, arm).elbow_pred, before)  # context given, not used


def test_context_model_trains_exports_and_measures_through_onnx(tmp_path):
    arms = [_arm_with_context(seed) for seed in range(3)]
    kind = pipeline.get_kind("window", (16,), max_epochs=1)
    kind = replace(kind, layout=("hand6d-window", 1, dict(kind.layout[2], context=["up", "other_hand"])))
    net, _, _ = pipeline.train_kind(kind, arms, progress=False)
    path = pipeline.export_kind(net, kind, tmp_path / "ctx.onnx", "ctx", arms)
    p = armodel.OnnxPredictor(path)
    assert p.context_names == ["up", "other_hand"] and p.meta["input"]["size"] == 52
    arm = arms[0]
    res = evaluate.run_arm(p, arm)
    x = data.arm_patterns(arm, kind.layout, pipeline.armspec.get_spec(*kind.spec)).x
    p.reset()
    np.testing.assert_array_equal(p.inputs(arm.hand_pos, arm.hand_rot, arm.measurements, t=arm.t,
                                           context=arm.context), x)
    # streaming in chunks (the history keeps the wider base rows) gives the batch's rows
    p.reset()
    chunks = [p.inputs(arm.hand_pos[i:i + 25], arm.hand_rot[i:i + 25], arm.measurements, t=arm.t[i:i + 25],
                       context={k: v[i:i + 25] for k, v in arm.context.items()}) for i in range(0, len(arm), 25)]
    np.testing.assert_allclose(np.concatenate(chunks), x, atol=1e-6)
    assert np.isfinite(res.elbow_pred).all()
    p.reset()
    with pytest.raises(ValueError, match="context"):
        p.predict_elbow(arm.hand_pos, arm.hand_rot, arm.measurements, t=arm.t)
    with pytest.raises(ValueError, match="context"):
        p.elbows_one([("right", arm.hand_pos[0].tolist(), arm.hand_rot[0].tolist())], arm.measurements, 0.0)
    # one frame at a time in plain floats (elbows_one with contexts) equals the batch
    p.reset()
    one = [p.elbows_one([("right", arm.hand_pos[k].tolist(), arm.hand_rot[k].tolist())], arm.measurements,
                        float(arm.t[k]), [{c: v[k].tolist() for c, v in arm.context.items()}])[0]
           for k in range(30)]
    np.testing.assert_allclose(np.array(one), res.elbow_pred[:30], atol=1e-6)


def test_calibrated_up_turns_each_performers_mean_up_onto_the_torso_y_axis():
    arms = []
    for performer, tilt in (("a", 0.3), ("b", -0.2)):
        arm = synthetic_arms(1, seed=1, seconds=4.0)[0]
        n = len(arm)
        wobble = axis_angle_matrix(np.tile([0.0, 0.0, 1.0], (n, 1)), 0.1 * np.sin(np.linspace(0, 6, n)))
        lean = axis_angle_matrix(np.array([1.0, 0.0, 0.0]), tilt)
        up_world = (wobble @ lean @ np.array([0.0, 1.0, 0.0]))
        arms.append(replace(arm, labels=dict(arm.labels, performer="p", take=performer),
                            context={"up": up_world, "up_world": up_world}))
    out = data.with_up_all(arms, "calibrated-take")  # one turn per take (one performer, two takes)
    same = data.with_up_all([replace(a, labels=dict(a.labels, performer=a.labels["take"])) for a in arms],
                            "calibrated")
    for b, c in zip(out, same):
        np.testing.assert_array_equal(b.context["up"], c.context["up"])
    for a, b in zip(arms, out):
        mean = b.context["up"].mean(axis=0)
        np.testing.assert_allclose(mean / np.linalg.norm(mean), [0.0, 1.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(b.context["up"], axis=1), 1.0, atol=1e-12)
        # one constant turn: the angles between frames' up vectors stay
        np.testing.assert_allclose(b.context["up"] @ b.context["up"][0], a.context["up_world"] @ a.context["up_world"][0],
                                   atol=1e-12)
    assert data.with_up_all(arms, "start") is arms


@pytest.mark.parametrize("members", ["window", "frame"])
def test_recipe_context_for_some_members_only(members, tmp_path):
    import torch

    from training import default_model

    arms = [_arm_with_context(seed) for seed in range(2)]
    net, kind, _, _ = default_model.train_recipe(arms, seeds=(0,), max_epochs=1, progress=False, hidden=(8,),
                                                 frame_hidden=(8,), context=["other_hand"], context_members=members)
    assert feats.input_size(*kind.layout) == 49 and feats.context_names(*kind.layout) == ["other_hand"]
    x = torch.from_numpy(data.arm_patterns(arms[0], kind.layout, pipeline.armspec.get_spec(*kind.spec)).x)
    moved = x.clone()
    moved[:, 10:13] += 1.0  # other context columns
    window, frame = net.members
    with torch.no_grad():
        blind, sees = (frame, window) if members == "window" else (window, frame)
        assert torch.equal(blind(x), blind(moved))
        assert not torch.allclose(sees(x), sees(moved))
    p = armodel.OnnxPredictor(pipeline.export_kind(net, kind, tmp_path / "m.onnx", "m", arms))
    assert np.isfinite(evaluate.run_arm(p, arms[0]).elbow_pred).all()


def test_noise_columns_put_their_own_noise_on_their_columns_only():
    import torch

    from training.data import Patterns
    from training.nets import ArmMLP
    from training.train import TrainConfig, fit

    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, 10)).astype(np.float32)
    p = Patterns(x, rng.normal(size=(64, 2)).astype(np.float32), np.ones(64, np.float32), np.arange(64) // 8)
    seen = []
    net = ArmMLP(10, (8,), 2)
    net.register_forward_pre_hook(lambda m, args: seen.append(args[0].clone()) if m.training else None)
    fit(net, p, p, TrainConfig(max_epochs=1, batch_size=64, noise_columns=((3, 5, 0.5),), progress=False))
    got, clean = seen[0].sort(0).values, torch.from_numpy(x).sort(0).values
    same = (got == clean).all(0)
    assert same.tolist() == [c not in (3, 4) for c in range(10)]


@pytest.fixture(scope="module")
def context_model(tmp_path_factory):
    """A small window model with both context inputs (one epoch: the wiring, not the accuracy, is under test)."""
    arms = [_arm_with_context(seed) for seed in range(3)]
    kind = pipeline.get_kind("window", (16,), max_epochs=1)
    kind = replace(kind, layout=("hand6d-window", 1, dict(kind.layout[2], context=["up", "other_hand"])))
    net, _, _ = pipeline.train_kind(kind, arms, progress=False)
    return pipeline.export_kind(net, kind, tmp_path_factory.mktemp("ctx") / "ctx.onnx", "ctx", arms)


def _capture(parts=("torso", "right_hand", "left_hand"), n=12):
    from armnet.body import THESIS_USERS
    from armnet.motion import task_motion
    from armnet.virtual_sensors import sensor_track

    cap = sensor_track(task_motion("rand", THESIS_USERS["B"], seed=3), parts=parts)
    sub = np.arange(0, 6 * n, 6)
    return {s: p[sub] for s, p in cap.track.stations.items()}, cap.calibration, cap.track.t[sub]


def test_the_body_solve_feeds_the_torso_rotations_up_and_the_other_hand(context_model):
    from armnet.body import TRANSMITTER_UP
    from armnet.rig_pose import solve_body

    sensors, cal, t = _capture()
    p = armodel.OnnxPredictor(context_model)
    body = solve_body(None, sensors, cal, p, t=t)
    tf, torso = body.torso_frame, body.parts["torso"]
    up = np.einsum("nji,j->ni", torso.rot, TRANSMITTER_UP)
    m = cal.measurements
    p.reset()
    want = armodel.predict_elbows(p, [
        ("right", tf["right_hand"].pos, tf["right_hand"].rot),
        ("left", ik.mirror_points(tf["left_hand"].pos), ik.mirror_rotations(tf["left_hand"].rot))], m, t=t,
        contexts=[{"up": up, "other_hand": tf["left_hand"].pos},
                  {"up": ik.mirror_points(up), "other_hand": ik.mirror_points(tf["right_hand"].pos)}])
    np.testing.assert_allclose(body.arms["right"].elbow_pred, want[0], atol=1e-12)
    np.testing.assert_allclose(body.arms["left"].elbow_pred, ik.mirror_points(want[1]), atol=1e-12)
    # without the other hand's part (or the up) there is nothing to feed: a clear refusal
    from armnet.arms import arm_context

    with pytest.raises(ValueError, match="other hand"):
        arm_context(["other_hand"], {"right_hand": tf["right_hand"]}, "right")
    with pytest.raises(ValueError, match="up"):
        arm_context(["up"], tf, "left")


def test_a_live_frame_with_a_context_model_equals_its_batch_row(context_model):
    """armnet.small_body's plain-float frame (the live path) feeds the same context as the batch."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_small_body import live_frames_equal_batch
    from test_spine import _rig_of

    from armnet.body import THESIS_USERS

    solver = _rig_of(THESIS_USERS["B"])
    sensors, cal, t = _capture()
    live_frames_equal_batch(solver, sensors, cal, armodel.OnnxPredictor(context_model), t)


def test_take_arms_carry_the_context_the_body_solve_feeds(tmp_path):
    """Arms from recorded takes (training on or personalising to them) get the same up and other hand as the live
    solve computes from the same sensors."""
    from armnet.arms import room_up
    from armnet.body import THESIS_USERS, part_poses, torso_frame
    from armnet.motion import task_motion
    from armnet.takes import TakeLabels, open_take, write_take_from_track
    from armnet.virtual_sensors import sensor_track
    from training.takes_data import arms_from_take

    parts = ("torso", "right_hand", "left_hand", "right_upper_arm")
    cap = sensor_track(task_motion("rand", THESIS_USERS["B"], seed=2, duration_s=4.0), parts=parts,
                       stations={i + 1: p for i, p in enumerate(parts)})
    path = write_take_from_track(tmp_path / "B-rand-1.take", cap.track, cap.calibration, TakeLabels("B", "rand", 1))
    take = open_take(path)
    (arm,) = arms_from_take(take, sides=["right"])
    raw = part_poses(take.sensor_track().stations, take.calibration())
    tf = torso_frame(raw)
    t = take.sensor_track().t
    keep = np.isin(t - t[0], arm.t)
    np.testing.assert_allclose(arm.context["up"], room_up(raw["torso"])[keep], atol=1e-12)
    np.testing.assert_allclose(arm.context["other_hand"], tf["left_hand"].pos[keep], atol=1e-12)
