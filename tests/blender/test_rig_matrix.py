"""The rig matrix in real Blender: every naming convention built from names and rest poses (tests/rig_matrix.py)
and every mocap family imported with Blender's own BVH importer, at rest and with the in-between bones posed or
animated: detected, solved, and Blender's evaluated hands on their targets; bone-map presets; resetting the
in-between bones."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from conftest import ext, metarig, rigify_generated, wait_frames
from test_rig_pose import _live_on, _pose_inbetween, _row, _smooth_motion, check_no_jumps, check_rig_follows

from armnet.body import THESIS_USERS
from armnet.model import HeuristicPredictor
from armnet.rig_names import detect
from armnet.rig_pose import RigSolver
from armnet.spine import solve_frames

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import rig_matrix  # noqa: E402


def _armature(bones, name):
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    for n, parent, head, tail, roll in bones:
        b = data.edit_bones.new(n)
        b.head, b.tail, b.roll = tuple(head), tuple(tail), roll
        if parent:
            b.parent = data.edit_bones[parent]
    bpy.ops.object.mode_set(mode='OBJECT')
    return obj


def _drive_and_check(scene, rig, user, mode, label, frames=20):
    rigmod = ext.submodule("rig")
    s = scene.armnet
    s.armature = rig
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    mapping = rigmod.mapping_from_settings(s)
    solver = RigSolver(rigmod.geometry(rig), mapping, user)
    rng = np.random.default_rng(4)
    inbetween = [n for n in solver.passive_names if n != mapping["root"]
                 and not solver.arm_chain[solver.chain_pos[solver.geometry.index[n]]]]
    if mode != "rest":
        assert inbetween, label
        _pose_inbetween(rig, inbetween, rng, animated=mode == "animated", frames=(1, frames // 2, frames))
    state = rigmod.PassiveState(rig, solver)
    writer = rigmod.PoseWriter(rig, solver.driven_names, mapping["root"])
    torso, head, arms = _smooth_motion(frames, user, rng)
    rots = []
    for f in range(1, frames + 1):
        scene.frame_set(f)
        rp = solver.solve(torso[f - 1:f], head[f - 1:f], {k: a.rows(slice(f - 1, f)) for k, a in arms.items()},
                          state.read(rig))
        writer.write(rp.quats[0], rp.root_location[0])
        bpy.context.view_layer.update()
        rots.append(check_rig_follows(rig, solver, rp, f"{label} {mode} frame {f}"))
    check_no_jumps(rots, f"{label} {mode}")
    return solver


def _matrix_rig(name, user):
    """``name`` of tests/rig_matrix.py built in Blender (CC and Unreal in centimetres, VRoid in an A-pose) and
    the role -> bone mapping it must be detected as."""
    scale = 100.0 if name in ("character_creator", "unreal") else 1.0
    bones, want = rig_matrix.build(name, user, "A" if name == "vroid" else "T", scale, seed=3)
    return _armature(bones, name), want


@pytest.mark.parametrize("mode", ["rest", "posed"])
@pytest.mark.parametrize("name", sorted(rig_matrix.RIGS))
def test_rig_matrix_in_blender(scene, name, mode):
    user = THESIS_USERS["B"]
    rig, want = _matrix_rig(name, user)
    solver = _drive_and_check(scene, rig, user, mode, name)
    assert solver.mapping == {**solver.mapping, **want}
    assert scene.armnet.rig_convention.startswith(
        next(c.label for c in __import__("armnet.rig_names").rig_names.CONVENTIONS
             if c.name == rig_matrix.RIGS[name][0]))


def _families():
    out = {}
    for d in (os.environ.get("ARMNET_MOCAP_DIR"), os.environ.get("ARMNET_MOCAP_EXTRA_DIR")):
        if d:
            for f in sorted(Path(d).rglob("*.bvh")):
                out.setdefault(f.parent.name, f)
    return out


#: the mocap families (folders of ../shared/mocap and ../shared/mocap-extra), and any other found there
FAMILIES = sorted({"bandai", "cmu_daz", "cmu_asf"} | set(_families()))


def _imported(family, mode):
    """The first clip of ``family`` imported with Blender's own BVH importer (its animation on every bone);
    at rest: its animation cleared."""
    fams = _families()
    if family not in fams:
        pytest.skip("ARMNET_MOCAP_DIR / ARMNET_MOCAP_EXTRA_DIR not set: real mocap tests skipped")
    bpy.ops.import_anim.bvh(filepath=str(fams[family]), frame_start=1, use_fps_scale=False)
    rig = bpy.context.object
    assert rig.type == 'ARMATURE'
    if mode == "rest":
        rig.animation_data_clear()
        for pb in rig.pose.bones:
            pb.matrix_basis.identity()
    bpy.context.view_layer.update()
    return rig


@pytest.mark.parametrize("mode", ["rest", "animated"])
@pytest.mark.parametrize("family", FAMILIES)
def test_mocap_families_imported_with_blenders_bvh_importer(scene, family, mode):
    """Blender's own BVH importer: at rest, or as imported, at a frame deep in the clip where spine, clavicles
    and neck are animated."""
    rig = _imported(family, mode)
    user = THESIS_USERS["B"]
    rigmod = ext.submodule("rig")
    s = scene.armnet
    s.armature = rig
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    assert "missing" not in s.rig_convention, s.rig_convention
    mapping = rigmod.mapping_from_settings(s)
    solver = RigSolver(rigmod.geometry(rig), mapping, user)
    state = rigmod.PassiveState(rig, solver)
    writer = rigmod.PoseWriter(rig, solver.driven_names, mapping["root"])
    # the importer's keys on the driven bones are replaced by ours each frame, as live does
    torso, head, arms = _smooth_motion(12, user, np.random.default_rng(1))
    rots = []
    for k, f in enumerate(range(200, 212)):
        scene.frame_set(f)
        passive = state.read(rig)
        if mode == "animated":
            assert np.abs(passive[0, :, :3, :3] - np.eye(3)).max() > 1e-3   # the clip poses them
        rp = solver.solve(torso[k:k + 1], head[k:k + 1], {a: v.rows(slice(k, k + 1)) for a, v in arms.items()},
                          passive)
        writer.write(rp.quats[0], rp.root_location[0])
        bpy.context.view_layer.update()
        rots.append(check_rig_follows(rig, solver, rp, f"{family} {mode} frame {f}"))
    check_no_jumps(rots, f"{family} {mode}")


def test_bone_map_presets_round_trip(scene, tmp_path):
    bones, _ = rig_matrix.build("daz_genesis", THESIS_USERS["B"])
    rig = _armature(bones, "Daz")
    s = scene.armnet
    s.armature = rig
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    rigmod = ext.submodule("rig")
    before = rigmod.mapping_from_settings(s)
    path = tmp_path / "daz_map.json"
    assert bpy.ops.armnet.save_bone_map(filepath=str(path)) == {'FINISHED'}
    s.bone_left_hand = ""
    s.bone_chest = "head"
    assert bpy.ops.armnet.load_bone_map(filepath=str(path)) == {'FINISHED'}
    assert rigmod.mapping_from_settings(s) == before
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(RuntimeError, match="bad.json: bone map is not UTF-8"):   # the operator's ERROR report
        bpy.ops.armnet.load_bone_map(filepath=str(bad))
    sess = ext.submodule("session")
    assert sess.STATE.status[0] == "ERROR" and "bad.json" in sess.STATE.status[1]


def test_reset_inbetween_bones_to_rest_and_key_them(scene):
    user = THESIS_USERS["B"]
    bones, _ = rig_matrix.build("mixamo", user)
    rig = _armature(bones, "Mix")
    s = scene.armnet
    s.armature = rig
    assert bpy.ops.armnet.detect_bones() == {'FINISHED'}
    names = ["mixamorig:Spine", "mixamorig:Neck", "mixamorig:LeftShoulder"]
    _pose_inbetween(rig, names, np.random.default_rng(0), animated=True)
    assert bpy.ops.armnet.reset_inbetween() == {'FINISHED'}
    for f in (1, 15, 30):
        scene.frame_set(f)
        for n in names:
            np.testing.assert_allclose(np.array(rig.pose.bones[n].matrix_basis), np.eye(4), atol=1e-6)
    compat = ext.submodule("compat")
    paths = {fc.data_path for fc in compat.fcurves(rig.animation_data.action)}
    assert f'pose.bones["{names[0]}"].rotation_quaternion' in paths


#: a generated Rigify rig's in-between controls (its other in-between bones are constraint-driven MCH/ORG bones)
RIGIFY_INBETWEEN = ["spine_fk.001", "spine_fk.002", "shoulder.L", "shoulder.R"]


@pytest.mark.parametrize("mode", ["rest", "animated"])
@pytest.mark.parametrize("which", sorted(rig_matrix.RIGS) + ["blender_metarig", "rigify_generated"] +
                         [f"bvh:{f}" for f in FAMILIES])
def test_live_and_bake_on_every_convention(scene, sess, which, mode):
    """Live, then the bake of the take recorded there, on every rig of the matrix, Blender's human metarig, a
    generated Rigify rig and every mocap family imported with Blender's BVH importer; at rest, and with spine,
    clavicles and neck animated (by the user; on the imported clips by the clip itself). Live: three frames at
    each sampled scene frame keep the bone lengths and have the hands on their targets (1 mm at human scale) and
    no elbow inside the torso, and turn no solved bone by over 30 degrees per 30 Hz device frame between them; after the bake all of that at every baked frame, and the baked action keeps the
    in-between animation."""
    user = THESIS_USERS["B"]
    if which.startswith("bvh:"):
        rig = _imported(which[4:], mode)
    elif which == "rigify_generated":
        rig = rigify_generated()
    elif which == "blender_metarig":
        rig = metarig()
    else:
        rig = _matrix_rig(which, user)[0]
    geom = ext.submodule("rig").geometry(rig)
    probe = RigSolver(geom, detect(geom.names, {b.name: b.parent.name if b.parent else None
                                                for b in rig.data.bones}).mapping, user)
    inbetween = [n for n in probe.passive_names if n != probe.mapping["root"]
                 and not probe.arm_chain[probe.chain_pos[geom.index[n]]]]
    if which == "rigify_generated":
        inbetween = RIGIFY_INBETWEEN
    assert len(inbetween) >= 3, inbetween   # spine segments, clavicles, neck
    if mode == "animated" and not which.startswith("bvh:"):
        _pose_inbetween(rig, inbetween, np.random.default_rng(9), animated=True, frames=(1, 40, 80))
    live = _live_on(scene, sess, rig)
    solver = live.solver
    if which != "rigify_generated":   # there they move the chain through constraints (read as evaluated)
        assert set(inbetween) <= set(solver.passive_names)
    assert bpy.ops.armnet.record_start() == {'FINISHED'}
    take_path = sess.STATE.recording.path
    for f in range(1, 80, 7):
        scene.frame_set(f)
        rots, t_dev = [], []
        for k in range(3):
            assert wait_frames(sess, 1) == 1, sess.STATE.status
            bpy.context.view_layer.update()
            np.testing.assert_allclose(live.passive, live.passive_state.read(rig), atol=1e-6)
            # every applied frame, the first after the scene frame changed too (solved by the solver thread on the
            # old in-between pose, its rig stage solved again on the new one: armnet.rig_pose.rig_on_passive)
            rots.append(check_rig_follows(rig, solver, live.last["solve"].rig, f"{which} {mode} live {f}.{k}"))
            t_dev.append(live.last["t"])
        # 30 degrees per 30 Hz device frame: behind a slow tick (a generated Rigify rig) the solver thread skips
        steps = max(1, round(max(np.diff(t_dev)) * 30))
        check_no_jumps(_solved(rots, solver), f"{which} {mode} live frame {f}", limit_deg=30.0 * steps)
    assert bpy.ops.armnet.record_stop() == {'FINISHED'}
    sess.stop_live()
    scene.armnet.bake_take = str(take_path)
    scene.armnet.bake_sample_keys = True   # keys at the device's samples: playback there is the solve itself
    assert bpy.ops.armnet.bake() == {'FINISHED'}, sess.STATE.status
    if mode == "animated":   # the in-between animation is part of the baked action (and so is played back)
        paths = {fc.data_path for fc in ext.submodule("compat").fcurves(rig.animation_data.action)}
        for name in inbetween:
            assert any(p.startswith(f'pose.bones["{name}"].rotation') for p in paths), name
    bake = ext.submodule("bake")
    out = bake.solve_take(take_path, solver, HeuristicPredictor())
    frames = scene.frame_start + (out["t"] - out["t"][0]) * bake.scene_fps(scene)
    body = solve_frames(solver, out["frames"], out["calibration"], HeuristicPredictor(), out["take"].stage_anchor(),
                        live.passive_state.over_frames(scene, rig, frames))
    rots = []
    for i in range(len(frames)):
        whole = int(np.floor(frames[i]))
        scene.frame_set(whole, subframe=float(frames[i] - whole))
        rots.append(check_rig_follows(rig, solver, _row(body.rig, i), f"{which} {mode} bake frame {frames[i]:.2f}"))
    assert len(rots) > 30
    assert np.all(np.diff(frames) < 1.5), np.diff(frames).max()   # about 30 Hz
    check_no_jumps(_solved(rots, solver), f"{which} {mode} bake")


def _solved(rots, solver):
    """The bones ArmNet solves: the head bone carries the head sensor's orientation as is, and the emulated task
    turns the head by up to 70 degrees between frames."""
    return [{k: v for k, v in r.items() if k != solver.mapping["head"]} for r in rots]
