"""armnet.rig_pose and armnet.rig_names without Blender: detection by names and structure, and a matrix of rigs
built from names and rest poses (at rest and with the in-between bones posed) whose hands land on their targets."""

from __future__ import annotations

import numpy as np
import pytest

from armnet.body import THESIS_USERS
from armnet.rig_names import detect
from armnet.rig_pose import RigGeometry, RigSolver


def _generated_rigify_like():
    """The shape of a generated Rigify rig (Blender 4.5's, trimmed): the FK arm controls hang through ORG/MCH
    bones from the upper FK spine control, and so do the neck and head controls; the chest control is beside."""
    bones = [  # name, parent, head, tail (metres, Z up, facing -Y)
        ("root", None, (0, 0, 0), (0, 0.3, 0)), ("torso", "root", (0, 0, 1.0), (0, 0.2, 1.0)),
        ("chest", "torso", (0, 0, 1.3), (0, 0.2, 1.3)), ("MCH-spine.003", "torso", (0, 0, 1.2), (0, 0, 1.3)),
        ("spine_fk.003", "MCH-spine.003", (0, 0, 1.3), (0, 0, 1.45)),
        ("ORG-spine.003", "spine_fk.003", (0, 0, 1.3), (0, 0, 1.45)),
        ("MCH-ROT-neck", "spine_fk.003", (0, 0, 1.5), (0, 0, 1.6)), ("neck", "MCH-ROT-neck", (0, 0, 1.5), (0, 0, 1.6)),
        ("MCH-ROT-head", "neck", (0, 0, 1.6), (0, 0, 1.8)), ("head", "MCH-ROT-head", (0, 0, 1.6), (0, 0, 1.8))]
    for s, x in (("L", 1), ("R", -1)):
        bones += [(f"ORG-shoulder.{s}", "ORG-spine.003", (0, 0, 1.45), (x * 0.18, 0, 1.45)),
                  (f"MCH-upper_arm_parent.{s}", f"ORG-shoulder.{s}", (x * 0.18, 0, 1.45), (x * 0.2, 0, 1.45)),
                  (f"upper_arm_fk.{s}", f"MCH-upper_arm_parent.{s}", (x * 0.18, 0, 1.45), (x * 0.46, 0, 1.45)),
                  (f"forearm_fk.{s}", f"upper_arm_fk.{s}", (x * 0.46, 0, 1.45), (x * 0.72, 0, 1.45)),
                  (f"MCH-hand_fk.{s}", f"forearm_fk.{s}", (x * 0.72, 0, 1.45), (x * 0.8, 0, 1.45)),
                  (f"hand_fk.{s}", f"MCH-hand_fk.{s}", (x * 0.72, 0, 1.45), (x * 0.8, 0, 1.45)),
                  (f"upper_arm_parent.{s}", f"ORG-shoulder.{s}", (x * 0.18, 0, 1.45), (x * 0.2, 0, 1.5))]
    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    return RigGeometry.from_heads_tails(names, parents, [b[2] for b in bones], [b[3] for b in bones])


def test_generated_rigify_like_rig_maps_onto_its_fk_controls():
    """The FK controls hang (through ORG/MCH bones) from the upper FK spine control: the detection takes the
    bone the shoulders and the head hang from as the chest."""
    geom = _generated_rigify_like()
    parents = {n: (geom.names[p] if p >= 0 else None) for n, p in zip(geom.names, geom.parents)}
    det = detect(geom.names, parents)
    assert det.mapping["right_upper_arm"] == "upper_arm_fk.R"
    assert det.convention == "rigify_generated" and det.mapping["chest"] == "spine_fk.003"
    assert det.mapping["root"] == "torso" and det.mapping["head"] == "head"
    assert det.switches == {"upper_arm_parent.L": {"IK_FK": 1.0}, "upper_arm_parent.R": {"IK_FK": 1.0},
                            "torso": {"neck_follow": 1.0, "head_follow": 1.0}}
    RigSolver(geom, det.mapping, THESIS_USERS["B"])


# ------------------------------------------------------------------------------------------------ the rig matrix
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import rig_matrix  # noqa: E402

from armnet.arms import solve_arms  # noqa: E402
from armnet.model import HeuristicPredictor  # noqa: E402
from armnet.poses import Poses  # noqa: E402
from armnet.rotations import axis_angle_matrix, matrix_from_quaternion  # noqa: E402


def _fk(geom, solver, rp, passive, f):
    """Blender's pose evaluation (pose = parent_pose @ rel @ basis) of the written quaternions, the root location
    and the in-between bones' transforms, independently of the solver: armature-space heads of every bone."""
    g = geom
    basis = {n: np.eye(4) for n in g.names}
    for j, n in enumerate(rp.bones):
        basis[n][:3, :3] = matrix_from_quaternion(rp.quats[f, j])
    for j, n in enumerate(solver.passive_names):
        if n != solver.mapping["root"]:
            basis[n] = passive[min(f, len(passive) - 1), j]
        else:
            basis[n][:3, :3] = passive[min(f, len(passive) - 1), j, :3, :3]
    basis[solver.mapping["root"]][:3, 3] = rp.root_location[f]
    pose = {}
    for i, n in enumerate(g.names):   # parents come before children in the matrix's lists
        p = g.parents[i]
        rel = g.rest[i] if p < 0 else np.linalg.inv(g.rest[p]) @ g.rest[i]
        pose[n] = (np.eye(4) if p < 0 else pose[g.names[p]]) @ rel @ basis[n]
    return pose


@pytest.mark.parametrize("posed", [False, True])
@pytest.mark.parametrize("pose", ["T", "A", "down"])
@pytest.mark.parametrize("rig", sorted(rig_matrix.RIGS))
def test_rig_matrix_detected_and_hands_on_targets(rig, pose, posed):
    user = THESIS_USERS["B"]
    scale = 100.0 if rig in ("character_creator", "unreal") else 1.0   # centimetre rigs
    bones, want = rig_matrix.build(rig, user, pose, scale, seed=len(rig))
    geom = rig_matrix.geometry(bones)
    parents = {b[0]: b[1] for b in bones}
    det = detect(geom.names, parents)
    assert det.convention == rig_matrix.RIGS[rig][0], det.describe()
    assert not det.missing, det.describe()
    for role, bone in want.items():
        assert det.mapping.get(role) == bone, (role, det.mapping.get(role), bone)
    solver = RigSolver(geom, det.mapping, user)
    assert solver.motion_scale == pytest.approx(scale, rel=1e-6)
    rng = np.random.default_rng(1)
    n = 8
    P = len(solver.passive_names)
    passive = np.broadcast_to(np.eye(4), (n, P, 4, 4)).copy()
    if posed:   # spine, clavicles, neck, twist bones (and the root's rotation) turned by up to ~25 degrees
        passive[:, :, :3, :3] = axis_angle_matrix(rng.normal(size=(n, P, 3)), rng.uniform(0, 0.4, (n, P)))
        for j, k in enumerate(solver.passive_k):   # twist bones inside an arm chain twist about their own axis
            if solver.arm_chain[k]:
                passive[:, j, :3, :3] = axis_angle_matrix(np.tile([0.0, 1.0, 0.0], (n, 1)), rng.uniform(-1, 1, n))
    torso = Poses(rng.normal(scale=0.03, size=(n, 3)), axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, .4, n)))
    head = Poses(np.zeros((n, 3)), axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, .5, n)))
    parts = {}
    for side, sx in (("right", -1), ("left", 1)):
        pos = np.array([sx * 0.25, -0.25, 0.3]) + rng.normal(scale=0.05, size=(n, 3))
        parts[f"{side}_hand"] = Poses(pos, axis_angle_matrix(rng.normal(size=(n, 3)), rng.uniform(0, 2, n)))
    arms = solve_arms(parts, user, HeuristicPredictor())
    rp = solver.solve(torso, head, arms, passive)
    for f in range(n):
        pose_f = _fk(geom, solver, rp, passive, f)
        for k, name in enumerate(rp.chain):
            np.testing.assert_allclose(pose_f[name], rp.pose[f, k], atol=1e-6 * scale, err_msg=name)
        for side in ("left", "right"):
            hand = pose_f[det.mapping[f"{side}_hand"]][:3, 3]
            m = solver.rig_measurements[side]
            if np.linalg.norm(rp.targets[f"{side}_hand"][f] - rp.shoulders[side][f]) < \
                    (m.upper_arm_m + m.forearm_m) * scale * (1 - 1e-4):
                assert np.linalg.norm(hand - rp.targets[f"{side}_hand"][f]) < 1e-3 * scale, (side, f)


def test_character_up_axis_is_chest_to_neck_like_the_torso_frame():
    """A rig whose head sits forward of its hips (root -> head 3.6 degrees off chest -> neck, as on a Daz
    figure): the character frame's up is chest -> neck, the rule the torso frame of armnet.skeletons uses, so a
    skeleton driven by its own motion has no constant wrist offset."""
    user = THESIS_USERS["B"]
    bones, _ = rig_matrix.build("daz_genesis", user)
    tilt = np.tan(np.radians(3.6)) * 0.8
    bones = [(n, p, h + ([0, -tilt, 0] if n == "head" else 0), t + ([0, -tilt, 0] if n == "head" else 0), r)
             for n, p, h, t, r in bones]
    geom = rig_matrix.geometry(bones)
    det = detect(geom.names, {b[0]: b[1] for b in bones})
    solver = RigSolver(geom, det.mapping, user)
    chest, neck = geom.head(geom.index[det.mapping["chest"]]), geom.head(geom.index[det.mapping["neck"]])
    up = (neck - chest) / np.linalg.norm(neck - chest)
    np.testing.assert_allclose(solver.K[:, 1], up, atol=1e-9)
    assert solver.warnings == []


def test_implausible_rest_pose_is_warned():
    user = THESIS_USERS["B"]
    bones, _ = rig_matrix.build("mixamo", user)
    up = []
    for n, p, h, t, r in bones:   # every arm bone straight up from the shoulder
        if any(k in n for k in ("Arm", "ForeArm", "Hand")) and "Shoulder" not in n:
            side = 1 if "Left" in n else -1
            base = np.array([side * user.shoulder_half_width_m, 0, 1.45])
            h = base + [0, 0, np.linalg.norm(h - base)]
            t = base + [0, 0, np.linalg.norm(t - base)]
        up.append((n, p, h, t, r))
    geom = rig_matrix.geometry(up)
    solver = RigSolver(geom, detect(geom.names, {b[0]: b[1] for b in up}).mapping, user)
    assert any("points up" in w for w in solver.warnings), solver.warnings
