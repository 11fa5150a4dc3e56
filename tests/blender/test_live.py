"""The live tick over the real serial path (emulator on a pty -> armnet reader -> live_tick) on real armatures:
Blender's evaluated bone positions are checked against armnet's own elbows and hands, computed here from the
same frame with armnet alone."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from conftest import metarig, mixamo_rig, wait_frames, world

from armnet.arms import solve_arms
from armnet.body import THESIS_USERS, torso_frame
from armnet.model import HeuristicPredictor
from armnet.rig_pose import to_stage


def _start(scene, sess, rig, model="heuristic"):
    s = scene.armnet
    s.armature = rig
    s.model_path = model  # "heuristic": armnet's stateless fallback, so armnet can redo the frame here exactly
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    assert bpy.ops.armnet.live_start() == {'FINISHED'}, sess.STATE.status
    assert wait_frames(sess, 20) == 20, sess.STATE.status
    bpy.context.view_layer.update()
    return sess.STATE.live, sess.STATE.device


def _armnet_expected(sess, dev, live):
    """Elbows and hands from armnet alone for the frame the rig shows (torso frame, and the stage torso)."""
    parts = sess.frame_detail(live, HeuristicPredictor()).parts
    arms = solve_arms(torso_frame(parts), dev.calibration.measurements, HeuristicPredictor())
    torso = to_stage(dev.anchor, parts["torso"])
    head = to_stage(dev.anchor, parts["head"])
    return arms, torso, head


def _to_world(rig, K, origin, ms, torso, p_torso):
    a = origin + K @ (torso.pos[0] * ms) + K @ torso.rot[0] @ (np.asarray(p_torso) * ms)
    return world(rig, a)


def test_mixamo_rig_matches_armnet_elbows_and_hands(scene, sess):
    user = THESIS_USERS["B"]
    rig = mixamo_rig(user)
    rig.location = (0.5, -0.2, 0.1)
    bpy.context.view_layer.update()
    live, dev = _start(scene, sess, rig)
    assert scene.armnet.rig_convention.startswith("Mixamo")
    assert live.solver.motion_scale == pytest.approx(1.0)
    arms, torso, head = _armnet_expected(sess, dev, live)
    # the test's own rig frame: left +X, up +Z, forward -Y, point between the shoulders at (0, 0, 1.45)
    K = np.stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]], axis=-1)
    origin = np.array([0.0, 0.0, 1.45])
    pb = rig.pose.bones
    for side, name in (("right", "Right"), ("left", "Left")):
        elbow = _to_world(rig, K, origin, 1.0, torso, arms[side].elbow[0])
        hand = _to_world(rig, K, origin, 1.0, torso, arms[side].hand[0])
        got_elbow = world(rig, pb[f"mixamorig:{name}ForeArm"].head)
        got_hand = world(rig, pb[f"mixamorig:{name}Hand"].head)
        np.testing.assert_allclose(got_elbow, elbow, atol=2e-4, err_msg=side)
        np.testing.assert_allclose(got_hand, hand, atol=2e-4, err_msg=side)
        # the hand bone carries the hand sensor's orientation: its rest frame carried onto the sensor's
        a_hand = K @ torso.rot[0] @ arms[side].hand_rot[0]
        r = np.array(pb[f"mixamorig:{name}Hand"].matrix)[:3, :3]
        rest = np.array(rig.data.bones[f"mixamorig:{name}Hand"].matrix_local)[:3, :3]
        np.testing.assert_allclose(r @ rest.T @ live.solver.rest_frames[f"{side}_hand"], a_hand, atol=1e-4)
    # head bone: rotated from rest as the head sensor is from the stage
    r = np.array(pb["mixamorig:Head"].matrix)[:3, :3] @ np.array(rig.data.bones["mixamorig:Head"].matrix_local)[:3, :3].T
    np.testing.assert_allclose(r, K @ head.rot[0] @ K.T, atol=1e-4)
    assert sess.STATE.status[0] == "INFO"


def test_mixamo_rig_with_the_shipped_model(scene, sess):
    """The shipped (temporal) network: downstream of its prediction the rig shows armnet's IK correction of
    the predicted elbow (armnet.ik, computed here) and the hand on its sensor."""
    from armnet.ik import ik_correct, mirror_points, place_hand

    user = THESIS_USERS["B"]
    rig = mixamo_rig(user)
    live, dev = _start(scene, sess, rig, model="")
    assert "heuristic" not in live.model_label
    body = live.last["solve"]  # the frame the rig shows, as the solver thread solved it
    torso = to_stage(dev.anchor, sess.frame_detail(live, HeuristicPredictor()).parts["torso"])
    K = np.stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]], axis=-1)
    origin = np.array([0.0, 0.0, 1.45])
    for side, name in (("right", "Right"), ("left", "Left")):
        hand = body.torso_frame[f"{side}_hand"].pos[0]
        canon = (lambda p: p) if side == "right" else mirror_points
        pred = canon(body.arms[side].elbow_pred[0])  # canonical (right-arm) space, as the network sees it
        h = canon(hand)[None]
        e = ik_correct(user.shoulder, pred[None], h, user.upper_arm_m, user.forearm_m)
        h_placed = place_hand(e, h, user.forearm_m)
        elbow = _to_world(rig, K, origin, 1.0, torso, canon(e[0]))
        np.testing.assert_allclose(world(rig, rig.pose.bones[f"mixamorig:{name}ForeArm"].head), elbow, atol=2e-4)
        np.testing.assert_allclose(world(rig, rig.pose.bones[f"mixamorig:{name}Hand"].head),
                                   _to_world(rig, K, origin, 1.0, torso, canon(h_placed[0])), atol=2e-4)


def test_rigify_metarig_hands_land_on_sensors(scene, sess):
    rig = metarig()
    live, dev = _start(scene, sess, rig)
    assert scene.armnet.rig_convention.startswith("Rigify")
    arms, torso, head = _armnet_expected(sess, dev, live)
    solver = live.solver
    pb = rig.pose.bones
    for side, sfx in (("right", "R"), ("left", "L")):
        hand = _to_world(rig, solver.K, solver.origin_rest, solver.motion_scale, torso, arms[side].hand[0])
        np.testing.assert_allclose(world(rig, pb[f"hand.{sfx}"].head), hand, atol=1e-3, err_msg=side)
        # the elbow keeps armnet's bend: the rig's upper arm points close to armnet's
        sh = world(rig, pb[f"upper_arm.{sfx}"].head)
        el = world(rig, pb[f"forearm.{sfx}"].head)
        want = _to_world(rig, solver.K, solver.origin_rest, solver.motion_scale, torso, arms[side].elbow[0]) - \
            _to_world(rig, solver.K, solver.origin_rest, solver.motion_scale, torso, arms[side].shoulder[0])
        cos = np.dot(el - sh, want) / np.linalg.norm(el - sh) / np.linalg.norm(want)
        assert cos > np.cos(np.radians(20)), (side, np.degrees(np.arccos(cos)))


def test_scale_to_user_and_first_person_camera(scene, sess):
    rig = metarig()
    cam = bpy.data.objects.new("HeadCam", bpy.data.cameras.new("HeadCam"))
    scene.collection.objects.link(cam)
    s = scene.armnet
    s.rig_scaling = 'USER'
    s.drive_camera = True
    s.head_camera = cam
    live, dev = _start(scene, sess, rig)
    assert rig.scale[0] == pytest.approx(1.0 / live.solver.motion_scale)
    arms, torso, head = _armnet_expected(sess, dev, live)
    pb = rig.pose.bones
    # world distances are now the user's metres
    for side, sfx in (("right", "R"), ("left", "L")):
        d_rig = np.linalg.norm(world(rig, pb[f"hand.{sfx}"].head) - world(rig, pb[f"forearm.{sfx}"].head))
        assert d_rig == pytest.approx(live.solver.rig_measurements[side].forearm_m, rel=1e-3)
    solver = live.solver
    fwd = solver.K @ head.rot[0] @ np.array([0.0, 0.0, 1.0])
    mw = np.array(rig.matrix_world)[:3, :3]
    fwd_world = mw @ fwd / np.linalg.norm(mw @ fwd)
    cam_view = -np.array(cam.matrix_world)[:3, 2]
    np.testing.assert_allclose(cam_view / np.linalg.norm(cam_view), fwd_world, atol=1e-4)
    assert np.linalg.norm(np.array(cam.matrix_world)[:3, 3] - world(rig, pb["spine.006"].head)) < 0.3


def test_rig_with_missing_bones_is_reported_not_raised(scene, sess):
    rig = mixamo_rig(THESIS_USERS["B"])
    s = scene.armnet
    s.armature = rig
    bpy.ops.armnet.detect_bones()
    s.bone_left_hand = "mixamorig:NoSuchBone"
    assert bpy.ops.armnet.connect() == {'FINISHED'}
    with pytest.raises(RuntimeError, match="bones not in the rig"):
        bpy.ops.armnet.live_start()
    assert sess.STATE.live is None
    assert sess.STATE.status[0] == "ERROR" and "NoSuchBone" in sess.STATE.status[1]


def test_loading_a_file_stops_the_session_cleanly(scene, sess, tmp_path):
    rig = mixamo_rig(THESIS_USERS["B"])
    live, dev = _start(scene, sess, rig)
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    take_path = sess.STATE.recording.path
    assert wait_frames(sess, 5) == 5
    blend = tmp_path / "other.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    assert sess.STATE.device is None and sess.STATE.live is None and sess.STATE.recording is None
    assert "file is being loaded" in sess.STATE.status[1]
    assert not [t for t in __import__("threading").enumerate() if t.name.startswith(("fastrak", "armnet-solve"))]
    from armnet.takes import open_take

    assert open_take(take_path).complete
    assert sess.live_tick(bpy.context) is False  # the timer finds nothing to do
