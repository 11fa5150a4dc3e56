"""armnet.task_contacts without Blender: the live contact rules agree with the generated motion's own contacts,
grasp / carry / touch / release, and hands taken from a RigPose into a scaled, rotated scene frame."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from armnet.body import THESIS_USERS
from armnet.motion import CYLINDER_TOP, GRIP_CENTER, PALM_OFFSET, palm_points, task_motion, task_scene
from armnet.rotations import axis_angle_matrix
from armnet.task_contacts import HandPose, ScenePlacement, TaskContacts, hands_in_scene


def test_live_sphere_contacts_equal_the_generated_motions_events():
    user = THESIS_USERS["B"]
    motion = task_motion("rand", user, seed=3, duration_s=20.0)
    scene = task_scene("rand", user)
    c = TaskContacts(spheres=scene["spheres"]["centers"], sphere_radii=scene["spheres"]["radius"])
    got = []
    for f in range(len(motion.t)):
        hands = {side: HandPose(side, motion.hand[side].pos[f], motion.hand[side].rot[f]) for side in ("right", "left")}
        got += [(f, e.index, e.side) for e in c.step(hands) if e.kind == "vanish"]
    want = [(e["frame"], e["object"], e["hand"]) for e in motion.meta["events"] if e["kind"] == "vanish"]
    assert want, "the generated motion touched no sphere"
    assert sorted(got) == sorted(want)
    assert (~c.alive).sum() == len(want)


def test_hand_points_are_armnet_motions():
    user = THESIS_USERS["C"]
    motion = task_motion("rot", user, seed=1, duration_s=3.0, active="left")
    f = len(motion.t) // 2
    for side in ("right", "left"):
        hand = HandPose(side, motion.hand[side].pos[f], motion.hand[side].rot[f])
        for offset in (PALM_OFFSET, GRIP_CENTER, CYLINDER_TOP):
            np.testing.assert_allclose(hand.point(offset), palm_points(motion, side, offset)[f], atol=1e-12)


def _hand(side, pos, rot=np.eye(3), scale=1.0):
    return HandPose(side, np.asarray(pos, float), np.asarray(rot, float), scale)


def test_grasp_carry_touch_release():
    scale = 2.0  # scene units per user metre
    cyl = np.eye(4)
    cyl[:3, 3] = [0.3, 0.1, 0.5]
    other = np.eye(4)
    other[:3, 3] = [5.0, 0.0, 0.0]
    target = np.array([0.0, 1.0, 0.0])
    c = TaskContacts(cylinders=[cyl, other], cylinder_radii=0.035 * scale, cylinder_heights=0.16 * scale,
                     target=target, target_radius=0.03 * scale, target_visible=False)
    # the right hand's grip centre at the first cylinder's centre, the left far away
    rot = axis_angle_matrix(np.array([0.2, 1.0, 0.3]), 0.7)
    grip_at = cyl[:3, 3] - scale * rot @ GRIP_CENTER
    hands = {"right": _hand("right", grip_at, rot, scale), "left": _hand("left", [-3.0, 0, 0], scale=scale)}
    assert c.step(hands, grasp=False) == []
    assert c.grasp_candidate(hands) == (0, "right")
    ev = c.step(hands, grasp=True)
    assert [(e.kind, e.index, e.side) for e in ev] == [("grasp", 0, "right")]
    assert c.target_visible  # a new turn
    # carried: a rigid motion of the hand moves the cylinder with it
    move = axis_angle_matrix(np.array([1.0, 0.0, 0.0]), 0.4)
    shift = np.array([0.1, 0.2, -0.1])
    moved = {"right": _hand("right", move @ grip_at + shift, move @ rot, scale), "left": hands["left"]}
    assert c.step(moved, grasp=True) == []
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = move, shift
    np.testing.assert_allclose(c.cylinders[0], t @ cyl, atol=1e-12)
    np.testing.assert_allclose(c.cylinders[1], other)
    # the top onto the target sphere: touch, the target vanishes, once
    top_rot = np.eye(3)
    at_target = {"right": _hand("right", target - scale * top_rot @ CYLINDER_TOP, top_rot, scale),
                 "left": hands["left"]}
    ev = c.step(at_target, grasp=True)
    assert [(e.kind, e.index) for e in ev] == [("touch", 0)] and not c.target_visible
    assert c.step(at_target, grasp=True) == []
    ev = c.step(at_target, grasp=False)
    assert [(e.kind, e.index) for e in ev] == [("release", 0)] and c.held is None


def test_left_hand_top_is_the_mirror_image():
    right = _hand("right", [0, 0, 0]).point(CYLINDER_TOP)
    left = _hand("left", [0, 0, 0]).point(CYLINDER_TOP)
    np.testing.assert_allclose(left, right * [-1, 1, 1])


def test_hands_in_scene_from_a_rig_pose_and_placement():
    rng = np.random.default_rng(0)
    frames = {f"{s}_hand": axis_angle_matrix(rng.normal(size=(2, 3)), rng.uniform(0, 2, 2)) for s in ("right", "left")}
    targets = {f"{s}_hand": rng.normal(size=(2, 3)) for s in ("right", "left")}
    rp = SimpleNamespace(frames=frames, targets=targets, scale=1.5)
    world = np.eye(4)
    r = axis_angle_matrix(np.array([0.3, -0.2, 1.0]), 1.1)
    world[:3, :3], world[:3, 3] = 0.5 * r, [1.0, 2.0, 3.0]
    hands = hands_in_scene(rp, world, frame=1)
    for side in ("right", "left"):
        h = hands[side]
        np.testing.assert_allclose(h.pos, 0.5 * r @ targets[f"{side}_hand"][1] + [1, 2, 3], atol=1e-12)
        np.testing.assert_allclose(h.rot, r @ frames[f"{side}_hand"][1], atol=1e-12)
        assert h.scale == pytest.approx(1.5 * 0.5)
        # a hand-frame point: the armature-space point (as RigPose.points computes it) through the world matrix
        p_arm = targets[f"{side}_hand"][1] + 1.5 * frames[f"{side}_hand"][1] @ (PALM_OFFSET * ([-1, 1, 1] if side == "left" else 1))
        np.testing.assert_allclose(h.point(PALM_OFFSET), 0.5 * r @ p_arm + [1, 2, 3], atol=1e-12)
    # the scene placement of task objects uses the same scale: a task-scene length maps as the hands' metres do
    solver = SimpleNamespace(K=np.eye(3), origin_rest=np.zeros(3), motion_scale=1.5)
    place = ScenePlacement(solver, world, [0.0, 1.0, 0.0])
    assert place.length(1.0) == pytest.approx(hands["right"].scale)
    np.testing.assert_allclose(place.point([0.0, 1.0, 0.0]), [1, 2, 3])
    m = place.cylinder_matrix([0.0, 1.0, 0.0])
    np.testing.assert_allclose(m[:3, :3] @ [0, 0, 1], r @ [0, 1, 0], atol=1e-12)  # the cylinder axis is up
