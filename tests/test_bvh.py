"""BVH import: strict parsing, forward kinematics, skeletons through the naming table, anatomical frames, labelled mocap files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from armnet.bvh import BvhError, forward_kinematics, parse_bvh, read_bvh, rest_positions
from armnet.mocap import body_motion_from_bvh, labels_from_name, load_bvh_body_motion, mocap_files
from armnet.rotations import euler_zyx_from_matrix, matrix_from_euler_zyx, rot_x, rot_y, rot_z
from armnet.rig_names import CONVENTIONS, convention
from armnet.skeletons import BVH_SPECIFICS, RigMap, detect, rig_for

FIXTURES = Path(__file__).parent / "fixtures" / "synthetic"


def mocap_dir() -> Path:
    root = os.environ.get("ARMNET_MOCAP_DIR")
    if not root or not Path(root).is_dir():
        pytest.skip("ARMNET_MOCAP_DIR not set: real mocap tests skipped")
    return Path(root)


# ------------------------------------------------------------------------------------------- parser and FK


def test_fixture_parses_with_end_site_and_channel_orders():
    m = read_bvh(FIXTURES / "two_joints.bvh")
    assert m.names == ["root", "arm", "arm_end"]
    assert list(m.parents) == [-1, 0, 1] and list(m.is_end) == [False, False, True]
    assert m.channels[1] == ("Yrotation", "Xrotation", "Zrotation") and m.channels[2] == ()
    assert m.n_frames == 3 and np.isclose(m.frame_time_s, 0.0333333)
    np.testing.assert_allclose(rest_positions(m, 1.0), [[1, 2, 3], [11, 2, 3], [11, 7, 3]])


def test_forward_kinematics_position_channels_and_rotation_order():
    pos, rot = forward_kinematics(read_bvh(FIXTURES / "two_joints.bvh"), unit_m=0.01)
    # frame 1: root moved to (100, 50, -20) cm (channels replace the offset) and turned 90 deg about Z
    np.testing.assert_allclose(pos[1] * 100, [[100, 50, -20], [100, 60, -20], [95, 60, -20]], atol=1e-9)
    np.testing.assert_allclose(rot[1, 0], rot_z(np.pi / 2), atol=1e-12)
    # frame 2: the arm's channels are Y X Z, so its rotation is Ry(90) @ Rx(90); the end site lands at +X
    np.testing.assert_allclose(rot[2, 1], rot_y(np.pi / 2) @ rot_x(np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(pos[2, 2] * 100, [15, 0, 0], atol=1e-9)


def _chain(order: str, values: str) -> str:
    return ("HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 3 " + order + "\n End Site\n {\n  OFFSET 1 0 0\n }\n}\n"
            "MOTION\nFrames: 1\nFrame Time: 0.01\n" + values + "\n")


def test_every_rotation_order_is_the_product_in_channel_order():
    angles = {"X": 0.3, "Y": -0.7, "Z": 1.1}
    basic = {"X": rot_x, "Y": rot_y, "Z": rot_z}
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        text = _chain(" ".join(f"{a}rotation" for a in order), " ".join(str(np.degrees(angles[a])) for a in order))
        _, rot = forward_kinematics(parse_bvh(text))
        expected = basic[order[0]](angles[order[0]]) @ basic[order[1]](angles[order[1]]) @ basic[order[2]](
            angles[order[2]])
        np.testing.assert_allclose(rot[0, 0], expected, atol=1e-12, err_msg=order)


GOOD = (FIXTURES / "two_joints.bvh").read_text()


@pytest.mark.parametrize(
    "mutate, line, problem",
    [
        (lambda t: t.replace("OFFSET 10 0 0", "OFFSET 10 zero 0"), 8, "expected a number"),
        (lambda t: t.replace("Yrotation Xrotation Zrotation", "Yrotation Xrotation Wrotation"), 9, "unknown channel"),
        (lambda t: t.replace("CHANNELS 3 Yrotation", "CHANNELS 4 Yrotation"), 10, "unknown channel 'End'"),
        (lambda t: t.replace("Frames: 3", "Frames: 4"), 22, "header says 4 frames"),
        (lambda t: t.replace("100 50 -20 90 0 0 0 0 0", "100 50 -20 90 0 0 0 0"), 20, "has 8 values"),
        (lambda t: t.replace("100 50 -20 90", "100 5O -20 90"), 20, "'5O' is not a number"),
        (lambda t: t.replace("100 50 -20 90", "100 nan -20 90"), 20, "non-finite"),
        (lambda t: t.replace("Frame Time: 0.0333333", "Frame Time: 0"), 18, "must be positive"),
        (lambda t: t.replace("JOINT arm", "JOINT root"), 6, "duplicate joint name"),
        (lambda t: t.split("MOTION")[0], None, "no MOTION section"),
        (lambda t: t.replace("\t\t}\n\t}\n}\nMOTION", "\t\t}\n\t}\nMOTION"), None, "file ends inside HIERARCHY"),
    ],
)
def test_malformed_files_name_file_line_and_problem(tmp_path, mutate, line, problem):
    bad = tmp_path / "bad.bvh"
    bad.write_text(mutate(GOOD))
    with pytest.raises(BvhError) as err:
        read_bvh(bad)
    msg = str(err.value)
    assert str(bad) in msg and problem in msg
    if line is not None:
        assert f"{bad}:{line}:" in msg


def test_binary_file_is_refused(tmp_path):
    bad = tmp_path / "bin.bvh"
    bad.write_bytes(b"\xff\xfe\x00\x01HIERARCHY")
    with pytest.raises(BvhError, match="not a text file"):
        read_bvh(bad)


# ------------------------------------------------------------------- synthetic rigs, presets, anatomical frames

# A world-aligned T-pose upper body (cm): bones along world axes, thumbs forward, palms down.
_BONES = [  # name, parent, offset
    ("Hips", None, (0, 90, 0)), ("Chest", "Hips", (0, 30, 0)), ("Neck", "Chest", (0, 25, 0)),
    ("Head", "Neck", (0, 10, 0)),
    ("L_Arm", "Chest", (18, 22, 0)), ("L_Fore", "L_Arm", (28, 0, 0)), ("L_Hand", "L_Fore", (25, 0, 0)),
    ("L_Mid", "L_Hand", (9, 0, 0)), ("L_Index", "L_Hand", (8, 0, 3)), ("L_Pinky", "L_Hand", (8, 0, -3)),
    ("R_Arm", "Chest", (-18, 22, 0)), ("R_Fore", "R_Arm", (-28, 0, 0)), ("R_Hand", "R_Fore", (-25, 0, 0)),
    ("R_Mid", "R_Hand", (-9, 0, 0)), ("R_Index", "R_Hand", (-8, 0, 3)), ("R_Pinky", "R_Hand", (-8, 0, -3)),
]
_ROLES = {"chest": "Chest", "neck": "Neck", "head": "Head"}
for _s, _p in (("left", "L"), ("right", "R")):
    _ROLES.update({f"{_s}_shoulder": f"{_p}_Arm", f"{_s}_elbow": f"{_p}_Fore", f"{_s}_wrist": f"{_p}_Hand",
                   f"{_s}_finger": f"{_p}_Mid", f"{_s}_index": f"{_p}_Index", f"{_s}_pinky": f"{_p}_Pinky"})


def _bvh_text(offsets: dict, local_rot: dict, root_pos: np.ndarray, names=None) -> str:
    """BVH text of ``_BONES`` with per-bone offsets (cm), local rotations (N,3,3) written as ZYX channels."""
    names = names or {}
    children = {b[0]: [c[0] for c in _BONES if c[1] == b[0]] for b in _BONES}
    lines, order = ["HIERARCHY"], []

    def emit(bone: str, depth: int) -> None:
        pad = " " * depth
        kind = "ROOT" if depth == 0 else "JOINT"
        lines.append(f"{pad}{kind} {names.get(bone, bone)}")
        lines.append(pad + "{")
        lines.append(pad + " OFFSET " + " ".join(f"{v:.10f}" for v in offsets[bone]))
        lines.append(pad + (" CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" if depth == 0
                            else " CHANNELS 3 Zrotation Yrotation Xrotation"))
        order.append(bone)
        for c in children[bone]:
            emit(c, depth + 1)
        if not children[bone]:
            lines.extend([pad + " End Site", pad + " {", pad + "  OFFSET 0 0 0", pad + " }"])
        lines.append(pad + "}")

    emit("Hips", 0)
    n = len(root_pos)
    lines += ["MOTION", f"Frames: {n}", "Frame Time: 0.0333333"]
    for i in range(n):
        vals = list(root_pos[i])
        for bone in order:
            vals += list(np.degrees(euler_zyx_from_matrix(local_rot[bone][i])))
        lines.append(" ".join(f"{v:.10f}" for v in vals))
    return "\n".join(lines) + "\n"


def _random_rotations(rng, n, scale):
    v = rng.normal(0, scale, (n, 3))
    return matrix_from_euler_zyx(v[:, 0], v[:, 1], v[:, 2])


def _reference_motion(rng, n=12):
    local = {b[0]: _random_rotations(rng, n, 0.5) for b in _BONES}
    root = rng.normal(0, 20, (n, 3)) + [0, 90, 0]
    return {b[0]: np.array(b[2], float) for b in _BONES}, local, root


def _reframed(offsets, local, rng, same_frame_as_parent=()):
    """The same physical motion on a rig whose every bone has its own local axes (bone_B = bone_A @ Q)."""
    q = {b[0]: _random_rotations(rng, 1, 2.0)[0] for b in _BONES}
    parent = {b[0]: b[1] for b in _BONES}
    for child in same_frame_as_parent:
        q[child] = q[parent[child]]
    off_b, loc_b = {}, {}
    for bone, p in parent.items():
        qp = np.eye(3) if p is None else q[p]
        off_b[bone] = qp.T @ offsets[bone]
        loc_b[bone] = qp.T @ local[bone] @ q[bone]
    return off_b, loc_b, q


def test_anatomical_frames_are_the_same_on_differently_oriented_rigs(tmp_path):
    rng = np.random.default_rng(3)
    offsets, local, root = _reference_motion(rng)
    rig = RigMap("test", dict(_ROLES))
    a = body_motion_from_bvh(parse_bvh(_bvh_text(offsets, local, root), "a.bvh"), rig)
    # the head frame comes from rest neck->head geometry, so it holds for rigs whose neck and head bones share
    # the chest's axes (true of every preset); every other bone gets its own random axes
    off_b, loc_b, _ = _reframed(offsets, local, rng, same_frame_as_parent=("Neck", "Head"))
    b = body_motion_from_bvh(parse_bvh(_bvh_text(off_b, loc_b, root), "b.bvh"), rig)
    for name in ("torso", "head"):
        np.testing.assert_allclose(getattr(b, name).rot, getattr(a, name).rot, atol=1e-7, err_msg=name)
        np.testing.assert_allclose(getattr(b, name).pos, getattr(a, name).pos, atol=1e-9, err_msg=name)
    for side in ("left", "right"):
        np.testing.assert_allclose(b.hand[side].rot, a.hand[side].rot, atol=1e-7)
        np.testing.assert_allclose(b.elbow[side], a.elbow[side], atol=1e-9)
    # a rig whose forearm and hand share axes needs no fingers: the thumb axis in hand-local axes instead
    off_c, loc_c, q = _reframed(offsets, local, rng, same_frame_as_parent=("L_Hand", "R_Hand"))
    no_fingers = {k: v for k, v in _ROLES.items() if not k.endswith(("finger", "index", "pinky"))}
    thumb = {"left": (q["L_Hand"].T @ [0, 0, 1]).tolist(), "right": (q["R_Hand"].T @ [0, 0, 1]).tolist()}
    c = body_motion_from_bvh(parse_bvh(_bvh_text(off_c, loc_c, root), "c.bvh"), RigMap("t", no_fingers, thumb_axis=thumb))
    for side in ("left", "right"):
        # the reference hand runs along the middle finger, this one along the forearm: same palm, same axes
        np.testing.assert_allclose(c.hand[side].rot, a.hand[side].rot, atol=1e-7)


def test_anatomical_position_is_the_torso_frame():
    """Arms hanging, palms forward, thumbs out: every part frame equals the torso's (X left, Y up, Z forward)."""
    offsets = {b[0]: np.array(b[2], float) for b in _BONES}
    local = {b[0]: np.eye(3)[None].repeat(2, 0) for b in _BONES}
    # frame 1: arms down (about Z) and forearms twisted so the palms face forward
    local["L_Arm"][1], local["R_Arm"][1] = rot_z(-np.pi / 2), rot_z(np.pi / 2)
    local["L_Fore"][1], local["R_Fore"][1] = rot_x(-np.pi / 2), rot_x(-np.pi / 2)
    root = np.array([[0, 90, 0], [0, 90, 0]], float)
    m = body_motion_from_bvh(parse_bvh(_bvh_text(offsets, local, root)), RigMap("test", dict(_ROLES)))
    np.testing.assert_allclose(m.torso.rot[1], np.eye(3), atol=1e-9)
    np.testing.assert_allclose(m.torso.pos[1], [0, 1.42, 0], atol=1e-9)  # between the shoulders, metres
    for side, sign in (("left", 1), ("right", -1)):
        np.testing.assert_allclose(m.hand[side].rot[1], np.eye(3), atol=1e-9, err_msg=side)
        np.testing.assert_allclose(m.wrist[side][1], [sign * 0.18, 1.42 - 0.53, 0], atol=1e-9)
        # T-pose (frame 0): palms down, fingers pointing away from the body
        hand = m.hand[side].rot[0]
        np.testing.assert_allclose(hand[:, 2], [0, -1, 0], atol=1e-9)
        np.testing.assert_allclose(hand[:, 1], [-sign, 0, 0], atol=1e-9)


_TABLE_ROLE = {"Hips": "root", "Chest": "chest", "Neck": "neck", "Head": "head"}
for _s, _p in (("left", "L"), ("right", "R")):
    _TABLE_ROLE.update({f"{_p}_{b}": (_s, r) for b, r in (("Arm", "upper_arm"), ("Fore", "forearm"), ("Hand", "hand"),
                                                          ("Mid", "finger"), ("Index", "index"), ("Pinky", "pinky"))})
_BVH_CONVENTIONS = [c.name for c in CONVENTIONS if c.name != "rigify_generated"]


def _named_like(conv_name: str, namespace: str = "") -> dict[str, str]:
    """synthetic bone -> its role's first name in the naming table's ``conv_name`` (bones without one keep
    theirs)."""
    conv = convention(conv_name)
    out = {}
    for bone, role in _TABLE_ROLE.items():
        side, role = role if isinstance(role, tuple) else (None, role)
        cands = conv.roles.get(role)
        if cands:
            tok = conv.sides[side] if side else ""
            out[bone] = namespace + cands[0].replace("{S}", tok).replace("{s}", tok[:1])
    return out


@pytest.mark.parametrize("conv, namespace", [(c, "") for c in _BVH_CONVENTIONS] +
                         [("mixamo", "mixamorig7:"), ("mixamo", "mixamorig:")])
def test_bvh_skeletons_are_detected_through_the_naming_table(conv, namespace):
    """Every convention of the one naming table, spelled in a BVH file (any namespace), is detected with its
    joints; the BVH specifics (units, skipped frames) come with it."""
    names = _named_like(conv, namespace)
    offsets = {b[0]: np.array(b[2], float) for b in _BONES}
    local = {b[0]: np.eye(3)[None] for b in _BONES}
    motion = parse_bvh(_bvh_text(offsets, local, np.array([[0, 90, 0.0]]), names), f"{conv}.bvh")
    rig = detect(motion)
    assert rig.name == conv
    for role, bone in _ROLES.items():
        if bone in names:
            assert rig.joints[role] == names[bone], role
    assert rig.unit_m == pytest.approx(0.01)   # 53 file units shoulder -> wrist: centimetres
    assert rig.skip_frames == BVH_SPECIFICS.get(conv, {}).get("skip_frames", 0)
    assert rig_for(motion, conv).joints == rig.joints


def test_motionbuilder_hand_bone_and_thumb_by_name():
    """The CMU MotionBuilder conversion: LeftHand only twists, LeftFingerBase carries the wrist's flexion (the
    hand bone), LThumb gives the palm's thumb edge."""
    names = dict(_named_like("mixamo"), L_Index="LThumb", L_Pinky="LeftFingerBase", R_Index="RThumb",
                 R_Pinky="RightFingerBase")
    offsets = {b[0]: np.array(b[2], float) for b in _BONES}
    local = {b[0]: np.eye(3)[None] for b in _BONES}
    rig = detect(parse_bvh(_bvh_text(offsets, local, np.array([[0, 90, 0.0]]), names), "mb.bvh"))
    assert rig.joint("left_hand") == "LeftFingerBase" and rig.joints["left_thumb"] == "LThumb"
    assert rig.joint("right_hand") == "RightFingerBase" and rig.joints["right_thumb"] == "RThumb"
    assert rig.joints["left_wrist"] == "LeftHand"


def test_user_mapping_json_and_its_errors(tmp_path):
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(RigMap("mine", dict(_ROLES), unit_m=0.0254, skip_frames=1).to_dict()))
    offsets = {b[0]: np.array(b[2], float) for b in _BONES}
    local = {b[0]: np.eye(3)[None].repeat(3, 0) for b in _BONES}
    motion = parse_bvh(_bvh_text(offsets, local, np.zeros((3, 3))), "x.bvh")
    m = body_motion_from_bvh(motion, path)
    assert m.meta["rig"] == "mine" and list(m.meta["frames"]) == [1, 2]
    np.testing.assert_allclose(np.linalg.norm(m.elbow["left"] - m.shoulder["left"], axis=1), 0.28 * 2.54)
    with pytest.raises(ValueError, match="no naming convention fits its joints"):
        rig_for(motion)
    bad = tmp_path / "bad.json"
    bad.write_text('{"joints": {"chest": "Chest"')
    with pytest.raises(ValueError, match="bad.json:1: rig mapping is not valid JSON"):
        rig_for(motion, bad)
    missing = tmp_path / "missing.json"
    missing.write_text(json.dumps({"joints": {**_ROLES, "chest": "Ribcage"}}))
    with pytest.raises(ValueError, match="x.bvh: rig 'custom' needs joints not in the file: chest=Ribcage"):
        rig_for(motion, missing)
    with pytest.raises(ValueError, match="missing roles"):
        RigMap("short", {"chest": "Chest"})


def test_labels_from_file_names():
    lab = labels_from_name("x/dataset-2_raise-up-left-hand_elderly_007.bvh")
    assert (lab.performer, lab.style, lab.content, lab.take) == ("bandai2A", "elderly", "raise-up-left-hand", 7)
    assert lab.take_name == "bandai2A-raise.up.left.hand.elderly-7"
    assert labels_from_name("dataset-2_wave-both-hands_masculine_001.bvh").performer == "bandai2B"
    assert labels_from_name("dataset-1_bow_chimpira_001.bvh").performer == "bandai1"
    assert labels_from_name("dataset-1_punch_normal_002.bvh").performer == "bandai1n"
    cmu = labels_from_name("14_07.bvh")
    assert (cmu.source, cmu.performer, cmu.content) == ("cmu", "cmu14", "trial7")
    assert labels_from_name("walk_fast.bvh").performer == "unknown"


# ------------------------------------------------------------------------------------------ real mocap


@pytest.fixture(scope="module")
def all_motions():
    """Every mocap file with its BodyMotion, loaded once for the tests below."""
    return [(f, load_bvh_body_motion(f.path)) for f in mocap_files(mocap_dir())]


def test_every_mocap_file_imports_with_rigid_bones(all_motions):
    assert len(all_motions) > 200
    seen_rigs = set()
    for f, m in all_motions:
        seen_rigs.add(m.meta["rig"])
        assert m.meta["rig"] == ("bandai" if f.labels.source == "bandai" else "daz"), f.path
        for side in ("left", "right"):
            for a, b in ((m.shoulder, m.elbow), (m.elbow, m.wrist)):
                length = np.linalg.norm(a[side] - b[side], axis=1)
                assert np.ptp(length) < 1e-6 and 0.15 < length[0] < 0.4, f.path
            # the hand's +Y runs up the forearm (a wrist rarely bends past 90 degrees)
            forearm = (m.elbow[side] - m.wrist[side]) / np.linalg.norm(m.elbow[side] - m.wrist[side], axis=1)[:, None]
            assert np.median(np.sum(forearm * m.hand[side].rot[:, :, 1], axis=1)) > 0.5, f.path
        width = np.linalg.norm(m.shoulder["left"] - m.shoulder["right"], axis=1)
        assert 0.15 < np.median(width) < 0.35, f.path
        # the torso frame is upright at the start and X points from the right shoulder to the left one
        assert m.torso.rot[0, 1, 1] > 0.75, f.path
        across = np.sum((m.shoulder["left"] - m.shoulder["right"]) * m.torso.rot[:, :, 0], axis=1) / width
        assert np.min(across) > 0.95, f.path
        assert np.allclose(np.diff(m.t), m.meta["frame_time_s"])
        np.testing.assert_array_equal(m.meta["up"], [0, 1, 0])  # both families are Y up
    assert seen_rigs == {"bandai", "daz"}


def test_cmu_daz_skips_its_t_pose_and_blend_frames():
    path = mocap_dir() / "cmu_daz" / "13_10.bvh"
    full = read_bvh(path)
    m = load_bvh_body_motion(path)
    assert m.meta["frames"][0] == 8 and len(m) == full.n_frames - 8
    t_pose = load_bvh_body_motion(path, skip_frames=0)
    # frame 0 is the T-pose: elbows straight out to the sides along the torso's X
    rel = t_pose.torso.rot[0].T @ (t_pose.elbow["left"][0] - t_pose.shoulder["left"][0])
    assert rel[0] > 0.99 * np.linalg.norm(rel)


def test_waving_palms_face_forward_on_bandai(all_motions):
    waves = [(f, m) for f, m in all_motions if f.labels.content in ("wave-left-hand", "wave-right-hand")]
    assert waves
    for f, m in waves:
        side = "left" if "left" in f.labels.content else "right"
        top = np.argmax(m.wrist[side][:, 1] - m.torso.pos[:, 1])
        palm = m.torso.rot[top].T @ m.hand[side].rot[top][:, 2]
        assert palm[2] > 0.5, (f.path, palm)


def test_performer_groups_share_a_hips_offset():
    offsets: dict[str, set] = {}
    for f in mocap_files(mocap_dir() / "bandai"):
        m = read_bvh(f.path)
        offsets.setdefault(f.labels.performer, set()).add(tuple(np.round(m.offsets[m.index("Hips")], 3)))
    for group in ("bandai1", "bandai2A", "bandai2B"):
        assert len(offsets[group]) == 1, group
    singles = [next(iter(offsets[g])) for g in ("bandai1", "bandai2A", "bandai2B")]
    assert len(set(singles)) == 3
    assert not offsets["bandai1n"] & set(singles)


def test_hanging_palms_face_the_body_on_both_skeleton_families(all_motions):
    """The same anatomical hand frame on both rigs: a relaxed hanging hand's palm (+Z) faces the thigh (some
    styles hang their hands otherwise, so per rig family the typical file)."""
    facing: dict[str, list[float]] = {}
    for f, m in all_motions:
        if f.labels.source == "bandai" and f.labels.take != 1:
            continue
        for side, medial in (("right", 1.0), ("left", -1.0)):
            low = m.shoulder[side][:, 1] - m.wrist[side][:, 1] > 0.42  # wrist well below the shoulder
            if low.sum() < 5:
                continue
            palm = np.einsum("nji,nj->ni", m.torso.rot[low], m.hand[side].rot[low][:, :, 2]).mean(axis=0)
            facing.setdefault(m.meta["rig"], []).append(medial * palm[0])
    assert set(facing) == {"bandai", "daz"}
    for rig, values in facing.items():
        assert np.median(values) > 0.6, (rig, values)
        assert np.mean(np.array(values) > 0.3) > 0.8, (rig, values)


def test_wrong_units_are_reported():
    offsets = {b[0]: np.array(b[2], float) for b in _BONES}
    local = {b[0]: np.eye(3)[None] for b in _BONES}
    motion = parse_bvh(_bvh_text(offsets, local, np.zeros((1, 3))), "metres.bvh")
    with pytest.raises(ValueError, match=r"metres.bvh: left upper arm is 28 m .*unit_m=1"):
        body_motion_from_bvh(motion, RigMap("m", dict(_ROLES), unit_m=1.0))


def test_z_up_files_are_recognised():
    offsets = {b[0]: np.array(b[2], float) for b in _BONES}
    local = {b[0]: np.eye(3)[None].repeat(2, 0) for b in _BONES}
    local["Hips"] = rot_x(np.pi / 2)[None].repeat(2, 0)  # the whole body stood up along +Z
    m = body_motion_from_bvh(parse_bvh(_bvh_text(offsets, local, np.zeros((2, 3))), "z.bvh"), RigMap("t", _ROLES))
    np.testing.assert_array_equal(m.meta["up"], [0, 0, 1])
    np.testing.assert_allclose(m.torso.rot[0][:, 1], [0, 0, 1], atol=1e-9)


def test_the_documented_mapping_example_is_a_valid_rig_map():
    import armnet.skeletons as sk

    doc = sk.__doc__
    example = doc[doc.index('{"name": "my_rig"'):doc.index("}}", doc.index('{"name": "my_rig"')) + 2]
    rig = RigMap.from_dict(json.loads(example))
    assert rig.joint("left_hand") == "L_Hand" and rig.thumb_axis["right"] == [0, 0, -1]


def test_position_channels_on_a_child_joint_replace_only_their_axes():
    text = ("HIERARCHY\nROOT r\n{\n OFFSET 0 0 0\n CHANNELS 1 Zrotation\n JOINT c\n {\n  OFFSET 10 20 30\n"
            "  CHANNELS 2 Yposition Xrotation\n  End Site\n  {\n   OFFSET 0 0 1\n  }\n }\n}\n"
            "MOTION\nFrames: 2\nFrame Time: 0.5\n0 20 0\n90 -5 90\n")
    pos, rot = forward_kinematics(parse_bvh(text), unit_m=1.0)
    np.testing.assert_allclose(pos[0, 1], [10, 20, 30])
    # frame 1: c's y becomes -5 (x, z keep the offset), rotated by the root's Rz(90); c turns Rx(90)
    np.testing.assert_allclose(pos[1, 1], rot_z(np.pi / 2) @ [10, -5, 30], atol=1e-12)
    np.testing.assert_allclose(pos[1, 2], pos[1, 1] + rot_z(np.pi / 2) @ rot_x(np.pi / 2) @ [0, 0, 1], atol=1e-12)
