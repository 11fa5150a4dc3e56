"""armnet.rig_pose against real Blender: rest matrices as Blender builds them, the pose Blender evaluates from
the solved quaternions, and one-frame (live) solves against the batch (bake) solve."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from conftest import ext, metarig, mixamo_rig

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
