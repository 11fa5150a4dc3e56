"""Procedural task motion: exact arms, hands on targets, plausible elbows, determinism, both sides."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from armnet import motion as M
from armnet.body import THESIS_USERS
from armnet.rotations import apply, normalize, transpose

USERS = ("A", "F", "J")  # long, short, longest arms of table A.1


@pytest.fixture(scope="module")
def motions():
    return {(u, task): M.task_motion(task, THESIS_USERS[u], seed=3) for u in USERS for task in M.TASKS}


def in_torso(m, p):
    return apply(transpose(m.torso.rot), p - m.torso.pos)


def test_segment_lengths_exact_and_finite(motions):
    for (u, task), m in motions.items():
        user = THESIS_USERS[u]
        for side in M.SIDES:
            ua = np.linalg.norm(m.elbow[side] - m.shoulder[side], axis=1)
            fa = np.linalg.norm(m.wrist[side] - m.elbow[side], axis=1)
            np.testing.assert_allclose(ua, user.upper_arm_m, atol=1e-9, err_msg=f"{u} {task} {side}")
            np.testing.assert_allclose(fa, user.forearm_m, atol=1e-9, err_msg=f"{u} {task} {side}")
            shoulder = in_torso(m, m.shoulder[side])
            want = user.shoulder if side == "right" else user.shoulder * [-1, 1, 1]
            np.testing.assert_allclose(shoulder, np.broadcast_to(want, shoulder.shape), atol=1e-9)
        for poses in (m.torso, m.head, m.hand["right"], m.hand["left"]):
            assert np.isfinite(poses.pos).all() and np.isfinite(poses.rot).all()
            np.testing.assert_allclose(poses.rot @ transpose(poses.rot), np.broadcast_to(np.eye(3), poses.rot.shape),
                                       atol=1e-9)
            np.testing.assert_allclose(np.linalg.det(poses.rot), 1.0, atol=1e-9)
        np.testing.assert_allclose(np.diff(m.t), 1 / 120.0)


def test_rand_hands_clear_the_spheres(motions):
    for u in USERS:
        m = motions[(u, "rand")]
        centers = np.asarray(m.meta["scene"]["spheres"]["centers"])
        events = m.meta["events"]
        assert len(centers) > 40
        assert len(events) >= 0.8 * len(centers), f"{u}: only {len(events)} of {len(centers)} spheres touched"
        assert len({e["object"] for e in events}) == len(events)  # a sphere vanishes once
        for e in events:  # each vanishing is a real contact in the motion
            palm = M.palm_points(m, e["hand"])[e["frame"]]
            assert np.linalg.norm(palm - centers[e["object"]]) <= M.SPHERE_RADIUS_M + M.HAND_CONTACT_M + 1e-9
        assert {e["hand"] for e in events} == {"right", "left"}
        assert abs(m.t[-1] - 60.0) < 1e-9


def test_rot_tasks_pick_turn_and_touch(motions):
    for (u, task), m in motions.items():
        if task == "rand":
            continue
        ev = m.meta["events"]
        kinds = Counter(e["kind"] for e in ev)
        assert kinds["grasp"] == 20 and kinds["touch"] == 20 and kinds["reset"] == 4, (u, task, kinds)
        order = [e["object"] for e in ev if e["kind"] == "touch"]
        assert order == [0, 1, 2, 3, 4, 4, 3, 2, 1, 0] * 2  # right to left, then back, twice
        sphere = np.asarray(m.meta["scene"]["target_sphere"]["center"])
        top = M.palm_points(m, "right", M.CYLINDER_TOP)
        thumb = M.thumb_axis(m, "right")
        for e in ev:
            up = thumb[e["frame"]]  # the held cylinder's axis, bottom to top
            if e["kind"] == "grasp":
                assert up[1] > 0.6, f"{u} {task}: cylinder not upright when picked up ({up})"
            if e["kind"] == "touch":
                assert up[1] < -0.6, f"{u} {task}: cylinder not turned over at the sphere ({up})"
                assert np.linalg.norm(top[e["frame"]] - sphere) <= M.TARGET_SPHERE_RADIUS_M + M.TOUCH_TOLERANCE_M


def test_highrot_is_raised_above_the_head(motions):
    for u in USERS:
        rot, high = motions[(u, "rot")], motions[(u, "highrot")]
        y_rot = np.asarray(rot.meta["scene"]["cylinders"]["centers"])[:, 1]
        y_high = np.asarray(high.meta["scene"]["cylinders"]["centers"])[:, 1]
        assert (y_high - y_rot > 0.4).all()
        grasps = [e["frame"] for e in high.meta["events"] if e["kind"] == "grasp"]
        assert (high.wrist["right"][grasps, 1] > high.head.pos[grasps, 1]).all()


def elbow_below_line(m, side):
    s, e, w = m.shoulder[side], m.elbow[side], m.wrist[side]
    axis = normalize(w - s)
    foot = s + np.sum((e - s) * axis, axis=1, keepdims=True) * axis
    up = m.torso.rot[:, :, 1]
    return np.sum((e - foot) * up, axis=1) < 0


def test_elbows_anatomically_plausible(motions):
    for (u, task), m in motions.items():
        hw = THESIS_USERS[u].shoulder_half_width_m
        for side, sign in (("right", -1), ("left", 1)):
            if task != "highrot":
                assert elbow_below_line(m, side).mean() > 0.9, (u, task, side)
            e = in_torso(m, m.elbow[side])
            inside = (e[:, 0] * sign < 0.7 * hw) & (e[:, 2] < 0.05) & (e[:, 1] > -0.6) & (e[:, 1] < 0.05)
            assert not inside.any(), f"{u} {task} {side}: elbow inside the torso"
            assert (e[:, 0] * sign > 0).all(), f"{u} {task} {side}: elbow across the midline"
            s, e, w = m.shoulder[side], m.elbow[side], m.wrist[side]
            bend = np.degrees(np.arccos(np.clip(np.sum(normalize(s - e) * normalize(w - e), axis=1), -1, 1)))
            assert bend.min() > 15.0 and np.percentile(bend, 50) < 170.0


def test_motion_is_smooth(motions):
    for (u, task), m in motions.items():
        for side in M.SIDES:
            v = np.diff(m.wrist[side], axis=0) * 120.0
            a = np.diff(v, axis=0) * 120.0
            assert np.linalg.norm(v, axis=1).max() < 3.0, (u, task, side)
            assert np.percentile(np.linalg.norm(a, axis=1), 99) < 20.0, (u, task, side)
            assert np.linalg.norm(np.diff(m.elbow[side], axis=0), axis=1).max() < 0.03, (u, task, side)
        assert np.linalg.norm(np.diff(m.head.pos, axis=0), axis=1).max() < 0.01
        sway = np.linalg.norm(m.torso.pos - m.torso.pos[0], axis=1)
        assert 0.001 < sway.max() < 0.15


def test_head_looks_at_the_task(motions):
    m = motions[("A", "rot")]
    sphere = np.asarray(m.meta["scene"]["target_sphere"]["center"])
    frames = [e["frame"] for e in m.meta["events"] if e["kind"] == "touch"]
    look = m.head.rot[frames][:, :, 2]
    to_sphere = normalize(sphere - m.head.pos[frames])
    angle = np.degrees(np.arccos(np.clip(np.sum(look * to_sphere, axis=1), -1, 1)))
    assert np.median(angle) < 20.0


def test_deterministic_by_seed_and_style_by_user():
    a = M.task_motion("rot", THESIS_USERS["B"], seed=7, duration_s=8.0)
    b = M.task_motion("rot", THESIS_USERS["B"], seed=7, duration_s=8.0)
    c = M.task_motion("rot", THESIS_USERS["B"], seed=8, duration_s=8.0)
    for side in M.SIDES:
        np.testing.assert_array_equal(a.elbow[side], b.elbow[side])
        np.testing.assert_array_equal(a.hand[side].rot, b.hand[side].rot)
    assert not np.allclose(a.wrist["right"], c.wrist["right"])
    assert a.meta["events"] == b.meta["events"]
    assert M.user_style(THESIS_USERS["B"]) == M.user_style(THESIS_USERS["B"])
    assert M.user_style(THESIS_USERS["B"]) != M.user_style(THESIS_USERS["C"])


def swivel_deg(m, side):
    s, e, w = (in_torso(m, x[side]) for x in (m.shoulder, m.elbow, m.wrist))
    if side == "left":
        s, e, w = (x * [-1, 1, 1] for x in (s, e, w))
    r, q = M._swivel_basis(normalize(w - s))
    return np.degrees(np.arctan2(np.sum((e - s) * q, 1), np.sum((e - s) * r, 1)))


def test_left_arm_mirrors_the_right(motions):
    m = motions[("A", "rand")]
    right, left = swivel_deg(m, "right"), swivel_deg(m, "left")
    assert abs(np.median(right) - np.median(left)) < 10.0
    wl = in_torso(m, m.wrist["left"])
    assert np.median(wl[:, 0]) > 0.1  # the left hand works on the left
    lefty = M.task_motion("rot", THESIS_USERS["A"], seed=3, active="left")
    assert Counter(e["kind"] for e in lefty.meta["events"])["touch"] == 20
    mirrored = in_torso(lefty, lefty.wrist["left"]) * [-1, 1, 1]
    righty = in_torso(motions[("A", "rot")], motions[("A", "rot")].wrist["right"])
    assert np.abs(np.median(mirrored, axis=0) - np.median(righty, axis=0)).max() < 0.05


def test_durations():
    assert len(M.task_motion("rand", THESIS_USERS["D"], seed=1, duration_s=2.0, rate_hz=60.0)) == 121
    full = M.task_motion("highrot", THESIS_USERS["D"], seed=1)
    short = M.task_motion("highrot", THESIS_USERS["D"], seed=1, duration_s=10.0)
    longer = M.task_motion("highrot", THESIS_USERS["D"], seed=1, duration_s=1.5 * full.t[-1])
    touches = lambda m: sum(e["kind"] == "touch" for e in m.meta["events"])  # noqa: E731
    assert touches(short) < touches(full) == 20 < touches(longer)
    assert abs(longer.t[-1] - 1.5 * full.t[-1]) < 1e-6
    with pytest.raises(ValueError, match="unknown task"):
        M.task_motion("dance", THESIS_USERS["D"])
    with pytest.raises(ValueError, match="duration_s must be positive"):
        M.task_motion("rand", THESIS_USERS["D"], duration_s=0.0)
    with pytest.raises(ValueError, match="active hand"):
        M.task_motion("rot", THESIS_USERS["D"], active="both")


def test_scenes_are_plain_data_within_reach():
    for u in THESIS_USERS.values():
        L = u.upper_arm_m + u.forearm_m
        for task in M.TASKS:
            scene = M.task_scene(task, u)
            assert json.loads(json.dumps(scene)) == scene
            origin = np.asarray(scene["torso_rest_origin"])
            shoulders = origin + np.array([u.shoulder, u.shoulder * [-1, 1, 1]])
            pts = np.asarray(scene["spheres"]["centers"] if task == "rand" else scene["cylinders"]["centers"])
            reach = np.linalg.norm(pts[:, None] - shoulders[None], axis=2).min(axis=1)
            assert (reach < 0.9 * L).all(), (task, u)


def test_hand_frame_conventions():
    s = np.array([[-0.2, 0.0, 0.0]] * 3)
    # straight hanging arm, supinated (palm forward): the torso's axes, as armnet.ik assumes
    e, h = s + [0, -0.3, 0], s + [0, -0.55, 0]
    rot = M._hand_frame(s[:1], e[:1], h[:1], np.radians([-90.0]))
    np.testing.assert_allclose(rot[0], np.eye(3), atol=1e-12)
    # forearm forward, psi 0: thumb up, palm facing the midline (+X); pronating 90° turns the palm down
    e, h = s + [0, -0.3, 0], s + [0, -0.3, 0.25]
    rot = M._hand_frame(s, e, h, np.radians([0.0, 90.0, -90.0]))
    np.testing.assert_allclose(-rot[0][:, 0], [0, 1, 0], atol=1e-2)
    np.testing.assert_allclose(rot[0][:, 2], [1, 0, 0], atol=1e-2)
    np.testing.assert_allclose(rot[1][:, 2], [0, -1, 0], atol=1e-2)
    np.testing.assert_allclose(rot[2][:, 2], [0, 1, 0], atol=1e-2)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)


def test_stylus_held_from_each_grasp_until_just_after_its_touch():
    mot = M.task_motion("rot", THESIS_USERS["B"], seed=3, duration_s=30.0, rate_hz=60.0)
    held = M.stylus_held(mot, mot.t)
    events = mot.meta["events"]
    grasps = [e for e in events if e["kind"] == "grasp"]
    touches = [e for e in events if e["kind"] == "touch"]
    assert len(grasps) >= 3 and len(touches) >= 2
    for g in grasps:
        f = g["frame"]
        assert held[f] == 1 and held[f - 1] == 0, g
    for e in touches:
        after = mot.t.searchsorted(e["t"] + M.STYLUS_RELEASE_AFTER_S + 0.02)
        assert held[mot.t.searchsorted(e["t"])] == 1 and held[after] == 0, e
    # one press per grasp: rising edges are exactly the grasps
    assert np.count_nonzero(np.diff(held.astype(int)) == 1) == len(grasps)
    rand = M.task_motion("rand", THESIS_USERS["B"], seed=3, duration_s=5.0)
    assert not M.stylus_held(rand, rand.t).any()
