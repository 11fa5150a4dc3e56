"""armnet.rig_pose against real Blender: rest matrices as Blender builds them, the pose Blender evaluates from
the solved quaternions, and one-frame (live) solves against the batch (bake) solve."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from conftest import ext, metarig, mixamo_rig, rigify_generated

from armnet.arms import solve_arms
from armnet.body import THESIS_USERS, Calibration, SensorOffset, part_poses, torso_frame
from armnet.model import HeuristicPredictor
from armnet.poses import Poses
from armnet.rig_names import detect
from armnet.rig_pose import RigError, RigGeometry, RigSolver, solve_body, stage_anchor
from armnet.rotations import axis_angle_matrix


def _random_arm_armature(rng):
    data = bpy.data.armatures.new("Rand")
    obj = bpy.data.objects.new("Rand", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    heads, tails, rolls = rng.normal(size=(12, 3)), rng.normal(size=(12, 3)), rng.uniform(-3, 3, 12)
    tails[-1] = heads[-1] + [0, -0.5, 0]   # pointing along -Y: Blender's special case
    for i in range(12):
        b = data.edit_bones.new(f"b{i}")
        b.head, b.tail, b.roll = heads[i], tails[i], rolls[i]
    bpy.ops.object.mode_set(mode='OBJECT')
    return obj, heads, tails, rolls


def test_rest_matrices_as_blender_builds_them(scene):
    rng = np.random.default_rng(3)
    obj, heads, tails, rolls = _random_arm_armature(rng)
    geom = ext.submodule("rig").geometry(obj)
    ours = RigGeometry.from_heads_tails(geom.names, geom.parents, heads, tails, rolls)
    for i, b in enumerate(obj.data.bones):
        np.testing.assert_allclose(ours.rest[i], np.array(b.matrix_local), atol=1e-5, err_msg=b.name)
        np.testing.assert_allclose(geom.rest[i], np.array(b.matrix_local), atol=1e-6)


def _frames(n, rng):
    torso = Poses(rng.normal(scale=0.05, size=(n, 3)), axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, .6, n)))
    head = Poses(np.zeros((n, 3)), axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, .8, n)))
    parts = {}
    for side, sx in (("right", -1), ("left", 1)):
        pos = np.array([sx * 0.3, -0.2, 0.3]) + rng.normal(scale=0.15, size=(n, 3))
        parts[f"{side}_hand"] = Poses(pos, axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, 2.5, n)))
    return torso, head, parts


@pytest.mark.parametrize("which", ["metarig", "mixamo"])
def test_blender_evaluates_the_solved_pose(scene, which):
    """Writing the solver's quaternions/root location into pose bones, Blender's own evaluation puts every
    chain bone where RigPose.pose says, and the hands on their targets."""
    rig = metarig() if which == "metarig" else mixamo_rig(THESIS_USERS["C"])
    rig.rotation_euler = (0.1, -0.2, 0.7)
    rig.location = (1, 2, 3)
    geom = ext.submodule("rig").geometry(rig)
    det = detect(geom.names)
    solver = RigSolver(geom, det.mapping, THESIS_USERS["B"])
    rng = np.random.default_rng(7)
    torso, head, parts = _frames(6, rng)
    arms = solve_arms(parts, THESIS_USERS["B"], HeuristicPredictor())
    rp = solver.solve(torso, head, arms)
    for pb in rig.pose.bones:
        pb.rotation_mode = 'QUATERNION'
    for f in range(len(torso)):
        for name, q in zip(rp.bones, rp.quats[f]):
            rig.pose.bones[name].rotation_quaternion = q
        rig.pose.bones[det.mapping["root"]].location = rp.root_location[f]
        bpy.context.view_layer.update()
        for k, name in enumerate(rp.chain):
            np.testing.assert_allclose(np.array(rig.pose.bones[name].matrix), rp.pose[f, k], atol=2e-5,
                                       err_msg=f"{which} frame {f} bone {name}")
        for side in ("right", "left"):
            hand = np.array(rig.pose.bones[det.mapping[f"{side}_hand"]].head)
            reach = solver.rig_measurements[side]
            if np.linalg.norm(rp.arms[side].hand[f] - reach.shoulder * (1 if side == "right" else [-1, 1, 1])) \
                    < reach.upper_arm_m + reach.forearm_m - 1e-6:
                np.testing.assert_allclose(hand, rp.targets[f"{side}_hand"][f], atol=2e-5)


@pytest.mark.parametrize("which", ["metarig", "mixamo"])
def test_one_frame_solves_equal_rows_of_the_batch_solve(scene, which):
    """The live session solves one frame at a time and the bake a whole take in one call, through the same
    armnet.rig_pose.solve_body: frame k alone gives row k of the batch (no cross-frame mixing, no shape
    special cases for N=1), and the batch's arms are armnet.arms.solve_arms' on the torso-frame parts."""
    rig = metarig() if which == "metarig" else mixamo_rig(THESIS_USERS["B"])
    geom = ext.submodule("rig").geometry(rig)
    mapping = detect(geom.names).mapping
    user = THESIS_USERS["H"]
    solver = RigSolver(geom, mapping, user)
    rng = np.random.default_rng(11)
    n = 40
    stations = {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"}
    offsets = {p: SensorOffset(offset_m=rng.normal(scale=0.05, size=3)) for p in stations.values()}
    cal = Calibration(user, stations, offsets, axis_angle_matrix(rng.normal(size=3), 0.3))
    sensors = {s: Poses(rng.normal(scale=0.4, size=(n, 3)), axis_angle_matrix(rng.normal(size=(n, 3)),
                                                                             rng.uniform(0, 3, n)))
               for s in stations}
    sensors[1] = Poses(rng.normal(scale=0.02, size=(n, 3)), axis_angle_matrix(rng.normal(size=(n, 3)),
                                                                             rng.uniform(0, .3, n)))
    batch = solve_body(solver, sensors, cal, HeuristicPredictor())
    anchor = stage_anchor(part_poses({1: sensors[1][:1]}, cal)["torso"])
    np.testing.assert_allclose(batch.anchor.rot, anchor.rot, atol=1e-12)
    arms = solve_arms(torso_frame(part_poses(sensors, cal)), user, HeuristicPredictor())
    rp = batch.rig
    for side in ("right", "left"):
        np.testing.assert_allclose(batch.arms[side].elbow, arms[side].elbow, atol=1e-12)
    for f in range(n):
        one = solve_body(solver, {s: p[f:f + 1] for s, p in sensors.items()}, cal, HeuristicPredictor(),
                         anchor=batch.anchor, t=np.array([0.1 * f]))
        r1 = one.rig
        assert r1.quats.shape == (1, len(rp.bones), 4) and r1.bones == rp.bones
        np.testing.assert_allclose(r1.quats[0], rp.quats[f], atol=1e-12, err_msg=f"frame {f}")
        np.testing.assert_allclose(r1.root_location[0], rp.root_location[f], atol=1e-12)
        np.testing.assert_allclose(r1.pose[0], rp.pose[f], atol=1e-12)
        for key in rp.targets:
            np.testing.assert_allclose(r1.targets[key][0], rp.targets[key][f], atol=1e-12)
        for key in rp.frames:
            np.testing.assert_allclose(r1.frames[key][0], rp.frames[key][f], atol=1e-12)
        for side in ("right", "left"):
            np.testing.assert_allclose(one.arms[side].elbow[0], arms[side].elbow[f], atol=1e-12)
        # points fixed in the hand frame: the palm point as armnet.rig_pose computes it for the task scenes
        off = np.array([0.0, -0.05, 0.02])
        want = rp.targets["right_hand"][f] + solver.motion_scale * rp.frames["right_hand"][f] @ off
        np.testing.assert_allclose(r1.points("right_hand", off)[0], want, atol=1e-12)
    assert np.all(np.abs(np.linalg.norm(rp.quats, axis=-1) - 1) < 1e-12)


def test_unusable_mappings_are_rig_errors(scene):
    rig = mixamo_rig(THESIS_USERS["B"])
    geom = ext.submodule("rig").geometry(rig)
    mapping = detect(geom.names).mapping
    with pytest.raises(RigError, match="lacks"):
        RigSolver(geom, {k: v for k, v in mapping.items() if k != "left_hand"}, THESIS_USERS["B"])
    with pytest.raises(RigError, match="not in the rig"):
        RigSolver(geom, dict(mapping, head="nope"), THESIS_USERS["B"])
    with pytest.raises(RigError, match="chain"):
        RigSolver(geom, dict(mapping, left_forearm=mapping["left_hand"], left_hand=mapping["left_forearm"]),
                  THESIS_USERS["B"])
    with pytest.raises(RigError, match="different bones"):
        RigSolver(geom, dict(mapping, root=mapping["chest"]), THESIS_USERS["B"])


# ------------------------------------------------------------------ the character's own pose (in-between bones)
def _smooth_motion(n, user, rng):
    """N frames at 30 Hz: a gently swaying torso and head, hands circling in front of the body (torso frame)."""
    t = np.arange(n) / 30.0
    torso = Poses(np.stack([0.02 * np.sin(t), 0.01 * np.sin(2 * t), 0.02 * np.cos(t)], -1),
                  axis_angle_matrix(np.tile([0.2, 1.0, 0.1], (n, 1)), 0.25 * np.sin(0.7 * t)))
    head = Poses(np.zeros((n, 3)), axis_angle_matrix(np.tile([1.0, 0.3, 0.0], (n, 1)), 0.3 * np.sin(t)))
    parts = {}
    for side, sx in (("right", -1), ("left", 1)):
        ph = rng.uniform(0, 6)
        pos = np.stack([sx * (0.25 + 0.08 * np.sin(1.3 * t + ph)), -0.25 + 0.12 * np.cos(1.1 * t + ph),
                        0.3 + 0.08 * np.sin(0.9 * t)], -1)
        parts[f"{side}_hand"] = Poses(pos, axis_angle_matrix(np.tile([sx * 0.3, 1.0, 0.2], (n, 1)),
                                                             0.5 + 0.4 * np.sin(1.7 * t + ph)))
    return torso, head, solve_arms(parts, user, HeuristicPredictor())


def _pose_inbetween(rig, names, rng, animated: bool, frames=(1, 15, 30)):
    """Rotate the in-between bones by up to about 25 degrees (each key a different rotation when animated)."""
    for name in names:
        pb = rig.pose.bones[name]
        pb.rotation_mode = 'QUATERNION'
        for f in (frames if animated else frames[:1]):
            q = np.concatenate([[1.0], rng.normal(scale=0.12, size=3)])
            pb.rotation_quaternion = q / np.linalg.norm(q)
            if animated:
                pb.keyframe_insert("rotation_quaternion", frame=f)
    bpy.context.view_layer.update()


def _angle_deg(a, b):
    c = (np.sum(a * b, axis=(-2, -1)) - 1) / 2   # trace(a.T @ b)
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def _elbow_inside_torso(elbow, ls):
    """An elbow (torso frame, user metres) inside the chest box below the shoulders."""
    return abs(elbow[0]) < 0.6 * ls and abs(elbow[2]) < 0.1 and -0.6 < elbow[1] < 0.02


def check_rig_follows(rig, solver, rp, label, tol_m=1e-3, hands=True) -> dict:
    """Blender's evaluated pose (after ``bpy`` evaluated the frame) against the solve ``rp`` (one frame): hands
    on their targets within ``tol_m`` at human scale (scaled with the rig) where reachable and no elbow inside
    the torso (unless not ``hands``), bone lengths kept. Returns the driven bones' armature-space rotations (for
    :func:`check_no_jumps`)."""
    pb = rig.pose.bones
    ms = solver.motion_scale
    for side in (("left", "right") if hands else ()):
        hand = np.array(pb[solver.mapping[f"{side}_hand"]].head)
        m = solver.rig_measurements[side]
        reach = (m.upper_arm_m + m.forearm_m) * ms
        if np.linalg.norm(rp.targets[f"{side}_hand"][0] - rp.shoulders[side][0]) < reach * (1 - 1e-4):
            err = np.linalg.norm(hand - rp.targets[f"{side}_hand"][0])
            assert err < tol_m * ms, (label, side, err / ms)
        assert not _elbow_inside_torso(rp.arms[side].elbow[0], solver.measurements.shoulder_half_width_m), \
            (label, side)
    rots = {}
    for name in solver.driven_names:
        b = pb[name]
        assert abs(np.linalg.norm(np.array(b.tail) - np.array(b.head)) - b.bone.length) < 1e-5 * ms, name
        rots[name] = np.array(b.matrix)[:3, :3]
    return rots


def check_no_jumps(rots: list[dict], label, limit_deg=30.0) -> None:
    """No driven bone turns by more than ``limit_deg`` between consecutive (30 Hz) frames."""
    for k in range(1, len(rots)):
        worst, name = max((_angle_deg(rots[k - 1][n], rots[k][n]), n) for n in rots[k])
        assert worst < limit_deg, (label, k, name, worst)


@pytest.mark.parametrize("mode", ["rest", "posed", "animated"])
@pytest.mark.parametrize("which", ["metarig", "mixamo"])
def test_inbetween_bones_keep_their_pose_and_hands_land(scene, which, mode):
    """Spine segments, clavicles and neck posed or animated by the user: the solver reads their evaluated basis
    for the frame it solves, so Blender puts every hand on its target whatever they do."""
    user = THESIS_USERS["B"]
    rig = metarig() if which == "metarig" else mixamo_rig(user)
    rigmod = ext.submodule("rig")
    geom = rigmod.geometry(rig)
    solver = RigSolver(geom, detect(geom.names).mapping, user)
    inbetween = [n for n in solver.passive_names if n != solver.mapping["root"]]
    assert len(inbetween) >= 3, inbetween   # spine segments, clavicles, neck
    rng = np.random.default_rng(5)
    if mode != "rest":
        _pose_inbetween(rig, inbetween, rng, animated=mode == "animated")
    state = rigmod.PassiveState(rig, solver)
    writer = rigmod.PoseWriter(rig, solver.driven_names, solver.mapping["root"])
    torso, head, arms = _smooth_motion(30, user, rng)
    rots = []
    for f in range(1, 31):
        bpy.context.scene.frame_set(f)
        passive = state.read(rig)
        if mode == "rest":   # (the root's location is ArmNet's own)
            keep = [j for j, n in enumerate(solver.passive_names) if n != solver.mapping["root"]]
            np.testing.assert_allclose(passive[:, keep], np.broadcast_to(np.eye(4), passive[:, keep].shape),
                                       atol=1e-6)
        rp = solver.solve(torso[f - 1:f], head[f - 1:f], {s: a.rows(slice(f - 1, f)) for s, a in arms.items()},
                          passive)
        writer.write(rp.quats[0], rp.root_location[0])
        bpy.context.view_layer.update()
        for k, name in enumerate(rp.chain):
            np.testing.assert_allclose(np.array(rig.pose.bones[name].matrix), rp.pose[0, k], atol=5e-5,
                                       err_msg=f"{which} {mode} frame {f} bone {name}")
        rots.append(check_rig_follows(rig, solver, rp, f"{which} {mode} frame {f}"))
    check_no_jumps(rots, f"{which} {mode}")


def test_passive_read_of_an_unchanged_rig_is_the_last_result(scene):
    """PassiveState.read returns its last result while no bone's matrices changed (a tick of a still rig does no
    math), and a fresh result as soon as one in-between bone moves."""
    user = THESIS_USERS["B"]
    rig = mixamo_rig(user)
    rigmod = ext.submodule("rig")
    geom = rigmod.geometry(rig)
    solver = RigSolver(geom, detect(geom.names).mapping, user)
    state = rigmod.PassiveState(rig, solver)
    first = state.read(rig)
    assert state.read(rig) is first
    name = next(n for n in solver.passive_names if n != solver.mapping["root"])
    pb = rig.pose.bones[name]
    pb.rotation_mode = 'QUATERNION'
    pb.rotation_quaternion = (0.96, 0.2, 0.1, 0.16)
    bpy.context.view_layer.update()
    moved = state.read(rig)
    assert moved is not first and not np.allclose(moved, first)
    np.testing.assert_array_equal(moved, rigmod.PassiveState(rig, solver).read(rig))


def _live_on(scene, sess, rig):
    from conftest import wait_frames

    s = scene.armnet
    s.armature = rig
    s.model_path = "heuristic"
    s.take_user, s.take_task = "B", "rand"
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.live_start() == {'FINISHED'}, sess.STATE.status
    assert wait_frames(sess, 5) == 5, sess.STATE.status
    return sess.STATE.live


def _row(rp, i):
    """Frame ``i`` of a RigPose as a one-frame RigPose (targets, arms, shoulders)."""
    import copy

    one = copy.copy(rp)
    one.targets = {k: v[i:i + 1] for k, v in rp.targets.items()}
    one.shoulders = {k: v[i:i + 1] for k, v in rp.shoulders.items()}
    one.arms = {k: v.rows(slice(i, i + 1)) for k, v in rp.arms.items()}
    return one


@pytest.mark.parametrize("how", ["deleted", "renamed"])
def test_live_ends_with_a_message_when_the_rig_goes(scene, sess, how):
    rig = mixamo_rig(THESIS_USERS["B"])
    _live_on(scene, sess, rig)
    name = rig.name
    if how == "deleted":
        bpy.data.objects.remove(rig)
    else:
        rig.name = "Renamed"
    for _ in range(5):
        sess.live_tick(bpy.context)
    assert sess.STATE.live is None
    level, text = sess.STATE.status
    assert level == "ERROR" and name in text and ("deleted" if how == "deleted" else "renamed") in text, text


@pytest.mark.parametrize("mode", ["rest", "posed"])
def test_generated_rigify_rig_is_driven_through_its_fk_controls(scene, mode):
    """A rig generated by Rigify from the metarig: detected as such, its IK/FK switches set to FK, its FK
    controls driven; its deform hands (DEF-hand) land on their targets, with the spine FK controls and the
    shoulder controls posed by the user."""
    user = THESIS_USERS["B"]
    rig = rigify_generated()
    rigmod = ext.submodule("rig")
    s = scene.armnet
    s.armature = rig
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert s.rig_convention.startswith("Rigify (generated"), s.rig_convention
    mapping = rigmod.mapping_from_settings(s)
    assert mapping["left_upper_arm"] == "upper_arm_fk.L" and mapping["chest"] == "spine_fk.003"
    assert "upper_arm_parent.L[IK_FK]" in rigmod.apply_switches(rig)
    assert rig.pose.bones["upper_arm_parent.R"]["IK_FK"] == 1.0
    solver = RigSolver(rigmod.geometry(rig), mapping, user)
    rng = np.random.default_rng(2)
    if mode == "posed":
        _pose_inbetween(rig, ["spine_fk.001", "spine_fk.002", "shoulder.L", "shoulder.R"], rng, animated=False)
    bpy.context.view_layer.update()
    state = rigmod.PassiveState(rig, solver)
    assert state.needs_evaluated
    writer = rigmod.PoseWriter(rig, solver.driven_names, solver.mapping["root"])
    torso, head, arms = _smooth_motion(12, user, rng)
    for f in range(12):
        passive = state.read(rig)
        rp = solver.solve(torso[f:f + 1], head[f:f + 1], {k: a.rows(slice(f, f + 1)) for k, a in arms.items()},
                          passive)
        writer.write(rp.quats[0], rp.root_location[0])
        bpy.context.view_layer.update()
        check_rig_follows(rig, solver, rp, f"rigify {mode} frame {f}")
        for side, tok in (("left", "L"), ("right", "R")):
            m = solver.rig_measurements[side]
            if np.linalg.norm(rp.targets[f"{side}_hand"][0] - rp.shoulders[side][0]) < \
                    (m.upper_arm_m + m.forearm_m) * solver.motion_scale * (1 - 1e-4):
                deform = np.array(rig.pose.bones[f"DEF-hand.{tok}"].head)
                assert np.linalg.norm(deform - rp.targets[f"{side}_hand"][0]) < 1e-3 * solver.motion_scale, \
                    (mode, f, side)
