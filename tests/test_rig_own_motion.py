"""A character driven by its own motion: a Daz-like skeleton whose head sits forward of its hips (root -> head a
few degrees off chest -> neck, 3.6 degrees on the Daz figure of issue #11), its BVH clip turned into virtual
sensors (armnet.virtual_sensors), and the rig built from the same skeleton solved from them: every hand lands on
the clip's own wrist, relative to the chest in the chest's frame, within 1 mm. (With the character's up taken
root -> head the hands sat a constant 2.6 cm off.)"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from armnet.body import THESIS_USERS
from armnet.bvh import forward_kinematics, parse_bvh
from armnet.mocap import body_motion_from_bvh
from armnet.model import HeuristicPredictor
from armnet.rig_names import detect
from armnet.rig_pose import RigGeometry, RigSolver, solve_body
from armnet.rotations import axis_angle_matrix, euler_zyx_from_matrix
from armnet.virtual_sensors import sensor_track

sys.path.insert(0, str(Path(__file__).parent))
import rig_matrix  # noqa: E402

TILT_DEG = 3.6
N = 40


def _skeleton():
    """The Daz-like rig of tests/rig_matrix.py with its head moved forward: bones [(name, parent, head, tail,
    roll)] in BVH axes (Y up, facing +Z), metres."""
    bones, _ = rig_matrix.build("daz_genesis", THESIS_USERS["B"])
    at = {b[0]: b[2] for b in bones}
    lean = np.arctan2(*(at["neckLower"] - at["chestUpper"])[1:])   # chest -> neck, from Z toward +Y (back)
    rise = at["head"][2] - at["hip"][2]
    forward = np.array([0, at["hip"][1] + rise * np.tan(lean - np.radians(TILT_DEG)) - at["head"][1], 0])
    to_bvh = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])   # Blender (Z up, facing -Y) -> BVH
    return [(n, p, to_bvh @ (h + (forward if n == "head" else 0)), to_bvh @ (t + (forward if n == "head" else 0)), r)
            for n, p, h, t, r in bones]


def _clip(bones, rng) -> str:
    """BVH text (cm, 30 fps) of ``bones``: the hips walking, the upper chest turning, both arms moving with the
    elbows bent; every other joint at rest."""
    heads = {b[0]: b[2] for b in bones}
    parent = {b[0]: b[1] for b in bones}
    kids = {b[0]: [c[0] for c in bones if c[1] == b[0]] for b in bones}
    t = np.arange(N) / 30.0
    local = {b[0]: np.repeat(np.eye(3)[None], N, 0) for b in bones}

    def wobble(axis, amp, freq, phase=0.0):
        return axis_angle_matrix(np.tile(axis, (N, 1)), amp * np.sin(freq * t + phase))

    local["chestUpper"] = wobble([0.3, 1.0, 0.2], 0.35, 2.0)
    for side, sx in (("l", 1.0), ("r", -1.0)):
        ph = rng.uniform(0, 6)
        local[f"{side}ShldrBend"] = (wobble([0, 0, 1], 0.5, 1.3, ph) @ wobble([0, 1, 0], 0.6, 1.1, ph)
                                     @ axis_angle_matrix(np.array([0, 0, 1.0]), -sx * 0.9))
        local[f"{side}ForearmBend"] = axis_angle_matrix(np.tile([0, 1.0, 0], (N, 1)),
                                                        sx * (0.9 + 0.4 * np.sin(1.7 * t + ph)))
    lines, order = ["HIERARCHY"], []

    def emit(name, depth):
        pad = " " * depth
        off = heads[name] - (heads[parent[name]] if parent[name] else 0)
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(pad + " OFFSET " + " ".join(f"{100 * v:.10f}" for v in off))
        lines.append(pad + (" CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" if depth == 0
                            else " CHANNELS 3 Zrotation Yrotation Xrotation"))
        order.append(name)
        for c in kids[name]:
            emit(c, depth + 1)
        if not kids[name]:
            lines.extend([pad + " End Site", pad + " {", pad + "  OFFSET 0 1 0", pad + " }"])
        lines.append(pad + "}")

    emit(bones[0][0], 0)
    root = 100 * (heads[bones[0][0]] + np.stack([0.1 * t, 0.01 * np.sin(6 * t), 0.3 * t], -1))
    lines += ["MOTION", f"Frames: {N}", "Frame Time: 0.0333333"]
    for i in range(N):
        vals = list(root[i])
        for name in order:
            vals += list(np.degrees(euler_zyx_from_matrix(local[name][i])))
        lines.append(" ".join(f"{v:.10f}" for v in vals))
    return "\n".join(lines) + "\n"


def test_daz_skeleton_driven_by_its_own_motion_puts_the_hands_on_its_wrists():
    bones = _skeleton()
    names = [b[0] for b in bones]
    geom = RigGeometry.from_heads_tails(names, [names.index(b[1]) if b[1] else -1 for b in bones],
                                       [b[2] for b in bones], [b[3] for b in bones], [b[4] for b in bones])
    det = detect(names, {b[0]: b[1] for b in bones})
    assert det.convention == "daz" and det.complete
    idx = {r: geom.index[b] for r, b in det.mapping.items()}
    up_spine = geom.head(idx["neck"]) - geom.head(idx["chest"])
    up_body = geom.head(idx["head"]) - geom.head(idx["root"])
    tilt = np.degrees(np.arccos(up_spine @ up_body / np.linalg.norm(up_spine) / np.linalg.norm(up_body)))
    assert tilt == pytest.approx(TILT_DEG, abs=1e-6)

    motion = parse_bvh(_clip(bones, np.random.default_rng(2)), "daz_own.bvh")
    body = body_motion_from_bvh(motion, skip_frames=0)
    assert body.meta["rig"] == "daz"
    cap = sensor_track(body)
    solver = RigSolver(geom, det.mapping, cap.calibration.measurements)
    assert solver.motion_scale == pytest.approx(1.0, abs=1e-6)
    rp = solve_body(solver, cap.track.stations, cap.calibration, HeuristicPredictor()).rig

    pos, rot = forward_kinematics(motion, unit_m=0.01)
    chest_j = motion.index("chestUpper")
    chest = rp.matrix(det.mapping["chest"])
    turn = chest[:, :3, :3] @ geom.rest[idx["chest"], :3, :3].T   # the chest bone's rotation from its rest
    for side in ("left", "right"):
        wrist_j = motion.index(det.mapping[f"{side}_hand"])
        want = np.einsum("nji,nj->ni", rot[:, chest_j], pos[:, wrist_j] - pos[:, chest_j])
        hand = rp.matrix(det.mapping[f"{side}_hand"])[:, :3, 3]
        got = np.einsum("nji,nj->ni", turn, hand - chest[:, :3, 3])
        err = np.linalg.norm(got - want, axis=1)
        assert err.max() < 1e-3, (side, err.max())
