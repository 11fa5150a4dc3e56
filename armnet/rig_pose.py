"""Turning ArmNet's body and arm poses into pose-bone rotations of a character rig (pure numpy; no bpy).

The add-on reads a rig's rest pose into :class:`RigGeometry` (bone names, parents, rest matrices in armature
space, i.e. Blender's ``Bone.matrix_local``) and a role mapping (:mod:`armnet.rig_names`); :class:`RigSolver` then
turns frames of torso/head poses and :class:`armnet.arms.ArmPoses` into local pose quaternions (Blender's
``PoseBone.rotation_quaternion``, w first) and a root location, vectorised over N frames. :func:`solve_body` runs
the whole path from sensor poses (part poses, torso frame, arms, rig); the same call serves one live frame (N=1,
on the add-on's solver thread) and a whole take for the bake.

Frames and decisions (written here, tested in tests/blender/test_rig_pose.py):

- **Stage frame.** Sensor poses arrive in the transmitter frame. The stage frame is the torso's pose at an anchor
  instant (the start of a live session or a take) with its tilt removed: origin at the torso, Y up, Z the torso's
  heading, X = Y x Z. The rig's rest pose is taken to be that anchor: at the anchor the character stands where and
  as it stands at rest, and afterwards it turns and moves as the torso does relative to the anchor.
- **Character frame K.** From the rest pose: X the character's left (right shoulder -> left shoulder), Y up (root
  -> head, orthogonalised), Z forward = X x Y, in armature space. A stage-frame direction ``v`` is ``K @ v`` in
  armature space; the torso and head are upright and facing forward at rest (their rest anatomical frames are K).
- **Scale.** The rig keeps its proportions; sensor positions are scaled by ``motion_scale`` = the rig's mean arm
  length (upper arm + forearm, armature units) over the user's, so full reach maps onto full reach. Setting the
  armature object's scale to ``1 / motion_scale`` ("scale to user") makes world positions equal the user's metres.
- **Arms on the rig.** The rig's own shoulders and bone lengths differ from the user's. Each arm is solved again
  on the rig: the hand target is the user's hand (torso frame, scaled), the elbow is put on the rig's IK circle
  by the same correction as armnet's (2.5.2) starting from armnet's elbow, so the hand lands on its sensor and the
  elbow keeps the network's bend plane. Segment frames come from :mod:`armnet.ik` as in :mod:`armnet.arms`
  (left arms mirrored there and back).
- **Rest anatomical frames of arm bones.** Hand: Y from the fingers toward the wrist (minus the hand bone's
  direction); X away from the thumb on a right hand (index -> pinky knuckle) and toward it on a left one; without
  finger bones the palm is taken to face down (down, or forward for a vertical hand, is its Z). Forearm: armnet's
  :func:`armnet.ik.forearm_frame` of the rest elbow, wrist and hand frame. Upper arm: Y elbow -> shoulder, X the
  rest elbow's hinge axis when the rest arm is bent by more than 3 degrees the natural way, else the hinge a
  natural bend would have (Y x forward).
- **Pose.** A driven bone's armature-space rotation is ``A_target @ A_rest.T @ R_rest`` (its rest frame carried
  onto the target anatomical frame), so its Y axis runs along the target segment. Its local (basis) rotation is
  ``R_rest.T @ R_rest_parent @ R_pose_parent.T @ R_pose`` (Blender's ``pose = pose_parent @ rest_parent^-1 @
  rest @ basis`` with the default inherit flags).
- **In-between bones keep the character's own pose.** Chain bones ArmNet does not drive (spine segments,
  clavicles, neck, twist bones; the root's rotation) take a local transform per frame (``passive``, see
  :meth:`RigSolver.passive_locals`): their evaluated basis for the frame solved (animation, a pose, or what
  constraints make of them), identity when not given. The arms are then solved on the shoulders where that pose
  puts them, frame by frame, so the hands land on their targets whatever the in-between bones do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from armnet.arms import ArmPoses, arm_already_on, mirror_arm, room_up, solve_arm_on, solve_arms
from armnet.body import SIDES, Measurements, part_poses, torso_frame
from armnet.ik import forearm_frame, mirror_points, mirror_rotations
from armnet.poses import Poses
from armnet.rig_names import REQUIRED
from armnet.rotations import normalize, quaternion_from_matrix

TRANSMITTER_UP = np.array([0.0, 0.0, -1.0])  # FASTRAK: +Z is down
ARM_ROLES = ("upper_arm", "forearm", "hand")


class RigError(ValueError):
    """A rig that cannot be driven (missing roles, degenerate rest pose), with the reason in the message."""


@dataclass
class RigGeometry:
    """A rig's rest pose: bone ``names`` (B,), ``parents`` (B,) index or -1, ``rest`` (B,4,4) armature-space rest
    matrices (Blender ``Bone.matrix_local``: columns X, Y (along the bone), Z and the head), ``lengths`` (B,)."""

    names: list[str]
    parents: np.ndarray
    rest: np.ndarray
    lengths: np.ndarray
    index: dict[str, int] = field(init=False)

    def __post_init__(self) -> None:
        self.names = list(self.names)
        self.parents = np.asarray(self.parents, dtype=int).reshape(-1)
        self.rest = np.asarray(self.rest, dtype=float).reshape(-1, 4, 4)
        self.lengths = np.asarray(self.lengths, dtype=float).reshape(-1)
        if not (len(self.names) == len(self.parents) == len(self.rest) == len(self.lengths)):
            raise RigError("rig geometry arrays differ in length")
        self.index = {n: i for i, n in enumerate(self.names)}

    @classmethod
    def from_heads_tails(cls, names, parents, heads, tails, rolls=None) -> "RigGeometry":
        """Build rest matrices the way Blender does from head, tail and roll (for tests and non-Blender use)."""
        heads, tails = np.asarray(heads, float), np.asarray(tails, float)
        rolls = np.zeros(len(heads)) if rolls is None else np.asarray(rolls, float)
        rest = np.zeros((len(heads), 4, 4))
        for i, (h, t, r) in enumerate(zip(heads, tails, rolls)):
            rest[i, :3, :3] = bone_rest_rotation(t - h, r)
            rest[i, :3, 3] = h
            rest[i, 3, 3] = 1.0
        return cls(names, parents, rest, np.linalg.norm(tails - heads, axis=1))

    def head(self, i: int) -> np.ndarray:
        return self.rest[i, :3, 3]

    def tail(self, i: int) -> np.ndarray:
        return self.rest[i, :3, 3] + self.rest[i, :3, 1] * self.lengths[i]

    def ancestors(self, i: int) -> list[int]:
        out = []
        p = self.parents[i]
        while p >= 0:
            out.append(int(p))
            p = self.parents[p]
        return out


def bone_rest_rotation(vector: np.ndarray, roll: float) -> np.ndarray:
    """Blender's ``vec_roll_to_mat3``: the bone frame whose Y runs along ``vector``, rolled by ``roll``."""
    y = normalize(np.asarray(vector, float))
    x_, y_, z_ = y
    # The rotation taking +Y onto y by the shortest arc (Blender's formulation, exact away from y = -Y).
    if 1.0 + y_ > 1e-9:
        theta = 1.0 + y_
        b = np.array([[1.0 - x_ * x_ / theta, -x_, -x_ * z_ / theta],
                      [x_, y_, z_],
                      [-x_ * z_ / theta, -z_, 1.0 - z_ * z_ / theta]]).T
    else:
        b = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(roll), np.sin(roll)
    roll_m = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]]).T
    return b @ roll_m


def rest_pose_warnings(upper: dict, fore: dict) -> list[str]:
    """Why a rest pose is implausible for anatomical frames (T, A and arms-down poses are fine): per side the
    upper-arm and forearm vectors (shoulder -> elbow, elbow -> wrist) in the character frame (X left, Y up)."""
    out = []
    for side in SIDES:
        u, f = normalize(np.asarray(upper[side], float)), normalize(np.asarray(fore[side], float))
        outward = u[0] * (1 if side == "left" else -1)
        if u[1] > 0.7:
            out.append(f"the {side} upper arm points up in the rest pose ({np.degrees(np.arcsin(min(u[1], 1))):.0f} "
                       "degrees above horizontal); the rest pose should be a T, A or arms-down pose")
        elif outward < -0.3:
            out.append(f"the {side} upper arm points across the body in the rest pose")
        elif np.dot(u, f) < 0.0:
            out.append(f"the {side} elbow is bent by more than 90 degrees in the rest pose")
    return out


def stage_anchor(torso: Poses, up: np.ndarray = TRANSMITTER_UP) -> Poses:
    """The stage frame (one pose) from torso part poses in the transmitter frame: the mean heading, no tilt."""
    up = normalize(np.asarray(up, float))
    fwd = torso.rot[:, :, 2].mean(axis=0)
    fwd = fwd - np.dot(fwd, up) * up
    if np.linalg.norm(fwd) < 1e-9:
        fwd = torso.rot[:, :, 1].mean(axis=0)  # lying down: use the torso's up axis as heading
        fwd = fwd - np.dot(fwd, up) * up
    fwd = normalize(fwd)
    rot = np.stack([np.cross(up, fwd), up, fwd], axis=-1)
    return Poses(torso.pos.mean(axis=0, keepdims=True), rot[None])


def to_stage(anchor: Poses, poses: Poses) -> Poses:
    """Transmitter-frame poses (N) in the stage frame of a one-pose ``anchor``."""
    rt = anchor.rot[0].T
    return Poses((poses.pos - anchor.pos[0]) @ rt.T, rt @ poses.rot)


def continuous_quaternions(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions are in the same hemisphere (no interpolation
    through the long way round); the first keeps its sign."""
    q = np.array(q, dtype=float, copy=True)
    qm = np.moveaxis(q, axis, 0)
    if len(qm) > 1:
        d = np.sum(qm[1:] * qm[:-1], axis=-1) < 0
        flips = np.cumsum(d, axis=0) % 2 == 1
        qm[1:][flips] *= -1
    return q


@dataclass
class RigPose:
    """The solve for N frames. ``quats`` (N,D,4) local pose quaternions (w,x,y,z) of ``bones`` (D names, the
    driven ones), ``root_location`` (N,3) the root's local location; ``pose`` (N,R,4,4) armature-space pose
    matrices of ``chain`` (R names: driven bones and their ancestors) as Blender will compute them;
    ``targets``: armature-space positions the rig should reach: ``{side}_elbow`` / ``{side}_hand`` (N,3);
    ``arms``: the arms solved again on the rig (torso frame, user metres, :meth:`RigSolver.rig_arms`);
    ``frames``: armature-space anatomical frames (N,3,3) of ``chest``, ``head`` and ``{side}_{upper_arm,forearm,
    hand}``; ``origin`` (N,3): the point between the rig's shoulders (the torso frame's origin), armature space."""

    bones: list[str]
    quats: np.ndarray
    root_location: np.ndarray
    chain: list[str]
    pose: np.ndarray
    targets: dict[str, np.ndarray]
    arms: dict[str, ArmPoses]
    frames: dict[str, np.ndarray] = field(default_factory=dict)
    origin: np.ndarray | None = None
    scale: float = 1.0      # the solver's motion_scale (armature units per user metre)
    shoulders: dict[str, np.ndarray] = field(default_factory=dict)   # {side}: (N,3) upper-arm heads, armature space

    def matrix(self, bone: str) -> np.ndarray:
        """The armature-space pose matrices (N,4,4) of ``bone`` (one of ``chain``)."""
        return self.pose[:, self.chain.index(bone)]

    def points(self, role: str, offset) -> np.ndarray:
        """Armature-space points (N,3) fixed in an arm part's anatomical frame: ``offset`` (3,) in the user's
        metres in that frame, from the part's joint (``{side}_hand`` -> the hand target), e.g. a palm point."""
        side, part = role.split("_", 1)
        joint = {"hand": "hand", "forearm": "elbow"}.get(part)
        if joint is None:
            raise ValueError(f"no joint point for {role!r}")
        return self.targets[f"{side}_{joint}"] + self.scale * np.einsum("nij,j->ni", self.frames[role],
                                                                        np.asarray(offset, float))


class RigSolver:
    """Precomputes everything about one rig and one user; :meth:`solve` is then cheap per frame."""

    def __init__(self, geometry: RigGeometry, mapping: dict[str, str], measurements: Measurements):
        missing = [r for r in REQUIRED if not mapping.get(r)]
        if missing:
            raise RigError(f"rig mapping lacks {', '.join(missing)}")
        absent = [f"{r}={mapping[r]!r}" for r in mapping if mapping[r] and mapping[r] not in geometry.index]
        if absent:
            raise RigError(f"bones not in the rig: {', '.join(absent)}")
        self.geometry = g = geometry
        self.mapping = dict(mapping)
        self.measurements = measurements
        idx = {r: g.index[b] for r, b in mapping.items() if b}
        self.role_index = idx
        chest = idx["chest"]
        for side in SIDES:
            if chest not in g.ancestors(idx[f"{side}_upper_arm"]):
                hint = ("; a generated Rigify rig moves its bones through constraints: drive its metarig (or a rig "
                        "whose deform bones form a plain hierarchy) instead" if "MCH-" in " ".join(g.names) else "")
                raise RigError(f"{mapping[f'{side}_upper_arm']} does not hang from the chest bone "
                               f"{mapping['chest']}{hint}")
            if idx[f"{side}_upper_arm"] not in g.ancestors(idx[f"{side}_forearm"]) or \
                    idx[f"{side}_forearm"] not in g.ancestors(idx[f"{side}_hand"]):
                raise RigError(f"{side} arm bones are not a chain upper arm -> forearm -> hand")
        if idx["root"] == chest:
            raise RigError(f"root and chest must be different bones ({mapping['root']})")
        if chest not in g.ancestors(idx["head"]):
            raise RigError(f"head bone {mapping['head']} does not hang from the chest bone {mapping['chest']}")
        if idx["root"] != chest and idx["root"] not in g.ancestors(chest):
            raise RigError(f"chest bone {mapping['chest']} does not hang from the root bone {mapping['root']}")

        # Character frame K (armature space) and the torso origin between the shoulders.
        sh = {s: g.head(idx[f"{s}_upper_arm"]) for s in SIDES}
        left = left_raw = sh["left"] - sh["right"]
        if np.linalg.norm(left) < 1e-9:
            raise RigError("the rig's shoulders coincide")
        left = normalize(left)
        # up: chest -> neck, the torso frame's own rule (armnet.skeletons), else root -> head
        up = g.head(idx["neck"]) - g.head(chest) if "neck" in idx else np.zeros(3)
        if np.linalg.norm(up - np.dot(up, left) * left) < 1e-6 * np.linalg.norm(left_raw):
            up = g.head(idx["head"]) - g.head(idx["root"])
        up = up - np.dot(up, left) * left
        if np.linalg.norm(up) < 1e-9:
            up = g.rest[idx["head"], :3, 1] - np.dot(g.rest[idx["head"], :3, 1], left) * left
        up = normalize(up)
        self.K = np.stack([left, up, np.cross(left, up)], axis=-1)
        self.origin_rest = 0.5 * (sh["left"] + sh["right"])

        lengths = {s: (g.lengths[idx[f"{s}_upper_arm"]], g.lengths[idx[f"{s}_forearm"]]) for s in SIDES}
        # Segment lengths as the distance between joints (bones need not be connected).
        seg = {}
        for s in SIDES:
            ua = np.linalg.norm(g.head(idx[f"{s}_forearm"]) - sh[s])
            fa = np.linalg.norm(g.head(idx[f"{s}_hand"]) - g.head(idx[f"{s}_forearm"]))
            seg[s] = (ua if ua > 1e-9 else lengths[s][0], fa if fa > 1e-9 else lengths[s][1])
        rig_arm = np.mean([a + b for a, b in seg.values()])
        user_arm = measurements.upper_arm_m + measurements.forearm_m
        self.motion_scale = float(rig_arm / user_arm)
        ms = self.motion_scale

        # The rig's arms in the (user-metric) torso frame, as canonical right arms.
        to_torso = lambda p: self.K.T @ (np.asarray(p) - self.origin_rest) / ms  # noqa: E731
        self.rig_measurements: dict[str, Measurements] = {}
        self.rest_frames: dict[str, np.ndarray] = {}  # role -> rest anatomical frame in armature space
        for s in SIDES:
            canon = (lambda p: p) if s == "right" else mirror_points
            canon_r = (lambda r: r) if s == "right" else mirror_rotations
            S = canon(to_torso(sh[s]))
            E = canon(to_torso(g.head(idx[f"{s}_forearm"])))
            H = canon(to_torso(g.head(idx[f"{s}_hand"])))
            ua, fa = seg[s][0] / ms, seg[s][1] / ms
            self.rig_measurements[s] = Measurements(max(abs(S[0]), 1e-3), float(ua), float(fa), tuple(S))
            hand_dir = canon(self.K.T @ g.rest[idx[f"{s}_hand"], :3, 1])
            hand_rest = self._hand_rest(s, hand_dir, canon, to_torso)
            fore_rest = forearm_frame(E[None], H[None], hand_rest[None])[0]
            upper_rest = self._upper_rest(S, E, H)
            for role, f in (("upper_arm", upper_rest), ("forearm", fore_rest), ("hand", hand_rest)):
                self.rest_frames[f"{s}_{role}"] = self.K @ canon_r(f)
        self.rest_frames["chest"] = self.K
        self.warnings = rest_pose_warnings({s: self.K.T @ (g.head(idx[f"{s}_forearm"]) - sh[s]) for s in SIDES},
                                           {s: self.K.T @ (g.head(idx[f"{s}_hand"]) - g.head(idx[f"{s}_forearm"]))
                                            for s in SIDES})
        self.rest_frames["head"] = self.K

        # Bones to write and the chain to evaluate (driven bones and their ancestors, parents first).
        driven = ["root", "chest", "head"] + [f"{s}_{r}" for s in SIDES for r in ARM_ROLES]
        self.driven_roles = driven
        chain: set[int] = set()
        for r in driven:
            chain.add(idx[r])
            chain.update(g.ancestors(idx[r]))
        self.chain = sorted(chain, key=lambda i: len(g.ancestors(i)))
        self.chain_pos = {b: k for k, b in enumerate(self.chain)}
        self.driven_bones = [idx[r] for r in dict.fromkeys(driven)]
        self.role_of = {}
        for r in driven:
            self.role_of.setdefault(idx[r], r)
        self.driven_k = np.array([self.chain_pos[b] for b in self.driven_bones])
        self.driven_has_parent = np.array([g.parents[b] >= 0 for b in self.driven_bones])
        self.driven_parent_k = np.array([self.chain_pos[g.parents[b]] if g.parents[b] >= 0 else 0
                                         for b in self.driven_bones])
        self.driven_rest_factor = np.stack([g.rest[b, :3, :3].T @ g.rest[g.parents[b], :3, :3]
                                            if g.parents[b] >= 0 else g.rest[b, :3, :3].T
                                            for b in self.driven_bones])
        self.driven_names = [g.names[b] for b in self.driven_bones]
        self.chain_names = [g.names[b] for b in self.chain]
        self.rel = np.stack([np.linalg.inv(g.rest[g.parents[b]]) @ g.rest[b] if g.parents[b] >= 0 else g.rest[b]
                             for b in self.chain])
        # per chain bone: its parent's chain position (-1: none), the driven role it carries (None: it follows
        # its parent at rest) and A_rest.T @ R_rest, which carries the rest frame onto the target frame
        self.chain_steps = []
        for b in self.chain:
            role = self.role_of.get(b)
            role = role if role in self.rest_frames else None
            pk = self.chain_pos[g.parents[b]] if g.parents[b] >= 0 else -1
            carry = self.rest_frames[role].T @ g.rest[b, :3, :3] if role is not None else None
            self.chain_steps.append((pk, role, carry))
        # passive chain bones (no target rotation: in-between bones and the root) and their order in ``passive``
        self.passive_k = [k for k, (_, role, _) in enumerate(self.chain_steps) if role is None]
        self.passive_names = [g.names[self.chain[k]] for k in self.passive_k]
        self.passive_slot = {k: j for j, k in enumerate(self.passive_k)}
        upper = {idx[f"{s}_upper_arm"] for s in SIDES}
        self.arm_chain = np.array([b in upper or bool(upper & set(g.ancestors(b))) for b in self.chain])
        self.upper_k = {s: self.chain_pos[idx[f"{s}_upper_arm"]] for s in SIDES}
        self.root_k = self.chain_pos[idx["root"]]
        root = idx["root"]
        self.moves_with_root = np.array([b == root or root in g.ancestors(b) for b in self.chain])
        self.origin_in_chest = np.linalg.inv(g.rest[chest]) @ np.append(self.origin_rest, 1.0)
        self.frame_solver = None   # armnet.small_body.FrameSolver of the last calibration (solve_one)

    # ------------------------------------------------------------------------------------------- rest frames
    def _hand_rest(self, side, hand_dir, canon, to_torso) -> np.ndarray:
        g, idx = self.geometry, self.role_index
        y = -normalize(hand_dir)
        x = None
        if f"{side}_index" in idx and f"{side}_pinky" in idx:
            d = canon(to_torso(g.head(idx[f"{side}_pinky"]))) - canon(to_torso(g.head(idx[f"{side}_index"])))
            d = d - np.dot(d, y) * y
            if np.linalg.norm(d) > 1e-9:
                x = normalize(d)
        if x is None:
            z = np.array([0.0, -1.0, 0.0])  # palm down
            if abs(np.dot(z, y)) > 0.9:
                z = np.array([0.0, 0.0, 1.0])  # hanging hand: palm forward
            z = normalize(z - np.dot(z, y) * y)
            x = np.cross(y, z)
        return np.stack([x, y, np.cross(x, y)], axis=-1)

    @staticmethod
    def _upper_rest(S, E, H) -> np.ndarray:
        y = normalize(S - E)
        fwd = np.array([0.0, 0.0, 1.0])
        zf = fwd - np.dot(fwd, y) * y
        if np.linalg.norm(zf) < 1e-6:
            zf = np.array([0.0, -1.0, 0.0]) - np.dot([0.0, -1.0, 0.0], y) * y
        natural = np.cross(y, normalize(zf))
        hinge = np.cross(H - E, E - S)
        sin_bend = np.linalg.norm(hinge) / max(np.linalg.norm(H - E) * np.linalg.norm(E - S), 1e-12)
        x = hinge if (sin_bend > np.sin(np.radians(3.0)) and np.dot(hinge, natural) > 0) else natural
        x = normalize(x - np.dot(x, y) * y)
        return np.stack([x, y, np.cross(x, y)], axis=-1)

    # -------------------------------------------------------------------------------------------------- solve
    def arms_already_on_rig(self, arms: dict[str, ArmPoses], shoulders: dict[str, np.ndarray] | None = None
                            ) -> dict[str, ArmPoses] | None:
        """:meth:`rig_arms` without solving again when armnet's arms already sit on the rig's shoulders
        (``shoulders`` per side (N,3), torso frame, user metres; default the rest ones) with its segment lengths
        (a rig of the user's proportions): :func:`armnet.arms.arm_already_on`; None when they do not."""
        out = {}
        for s in SIDES:
            m = self.rig_measurements[s]
            sh = m.shoulder if s == "right" else mirror_points(m.shoulder)
            out[s] = arm_already_on(arms[s], sh if shoulders is None else shoulders[s], m.upper_arm_m, m.forearm_m)
            if out[s] is None:
                return None
        return out

    def rig_arms(self, arms: dict[str, ArmPoses], shoulders: dict[str, np.ndarray] | None = None
                 ) -> dict[str, ArmPoses]:
        """armnet's arms (torso frame) solved again on the rig's shoulders and lengths (user metric); both arms
        in one batch as right arms (the left mirrored there and back). ``shoulders``: per side (N,3) the rig's
        shoulder joints in the torso frame (user metres) where the in-between bones put them (default: rest)."""
        reused = self.arms_already_on_rig(arms, shoulders)
        if reused is not None:  # IK once: armnet's arms already have the rig's shoulders and lengths
            return reused
        right, left = arms["right"], mirror_arm(arms["left"])
        n = len(right.hand)
        m = [self.rig_measurements[s] for s in SIDES]
        if shoulders is None:
            sh = np.repeat([m[0].shoulder, m[1].shoulder], n, axis=0)
        else:
            sh = np.concatenate([np.broadcast_to(shoulders["right"], (n, 3)),
                                 mirror_points(np.broadcast_to(shoulders["left"], (n, 3)))])
        both = solve_arm_on(Poses(np.concatenate([right.hand, left.hand]),
                                  np.concatenate([right.hand_rot, left.hand_rot])),
                            sh,
                            np.repeat([m[0].upper_arm_m, m[1].upper_arm_m], n),
                            np.repeat([m[0].forearm_m, m[1].forearm_m], n),
                            np.concatenate([right.elbow, left.elbow]))
        return {"right": both.rows(slice(0, n)), "left": mirror_arm(both.rows(slice(n, 2 * n)))}

    def passive_locals(self, basis: np.ndarray, evaluated: np.ndarray | None = None,
                       use_evaluated: np.ndarray | None = None) -> np.ndarray:
        """The ``passive`` argument of :meth:`solve` (N,P,4,4) from a rig's state over N frames: ``basis``
        (N,B,4,4) every bone's local basis (Blender ``PoseBone.matrix_basis``); with ``evaluated`` (N,B,4,4)
        armature-space poses (``PoseBone.matrix``, after constraints) and ``use_evaluated`` (B,) bool, those
        bones (constrained ones) take the local transform their evaluated pose implies relative to their
        parent's: ``rel^-1 @ pose_parent^-1 @ pose``."""
        g = self.geometry
        bones = [self.chain[k] for k in self.passive_k]
        out = np.array(np.asarray(basis, float)[:, bones], copy=True)
        if evaluated is not None and use_evaluated is not None:
            ev = np.asarray(evaluated, float)
            for j, (k, b) in enumerate(zip(self.passive_k, bones)):
                if use_evaluated[b]:
                    p = g.parents[b]
                    parent = ev[:, p] @ self.rel[k] if p >= 0 else self.rel[k][None]   # pose = parent @ rel @ local
                    out[:, j] = np.linalg.solve(parent, ev[:, b])
        if self.root_k in self.passive_slot:
            out[:, self.passive_slot[self.root_k], :3, 3] = 0.0   # the root's translation is ArmNet's
        return out

    def solve(self, torso: Poses, head: Poses | None, arms: dict[str, ArmPoses],
              passive: np.ndarray | None = None) -> RigPose:
        """``torso``/``head``: part poses in the stage frame (N); ``arms``: :func:`armnet.arms.solve_arms`
        output (torso frame, user metres); ``passive`` (N or 1, P, 4, 4): local transforms of
        ``passive_names`` (see :meth:`passive_locals`; None: rest). Returns the local pose of every driven bone."""
        g, K, ms = self.geometry, self.K, self.motion_scale
        n = len(torso)
        a_torso = K @ torso.rot                                    # torso anatomical frame, armature space
        a_head = K @ head.rot if head is not None else a_torso
        if passive is not None:
            passive = np.asarray(passive, float)
            if passive.ndim != 4 or passive.shape[1:] != (len(self.passive_k), 4, 4) or len(passive) not in (1, n):
                raise ValueError(f"passive bone transforms must be (N, {len(self.passive_k)}, 4, 4) for "
                                 f"{self.passive_names}, got {passive.shape}")
            passive = np.array(np.broadcast_to(passive, (n,) + passive.shape[1:]), copy=True)
            if self.root_k in self.passive_slot:
                passive[:, self.passive_slot[self.root_k], :3, 3] = 0.0   # the root's translation is ArmNet's
        targets_rot = {"chest": a_torso, "head": a_head}
        R = len(self.chain)
        pose = np.zeros((n, R, 4, 4))
        pose[:, :, 3, 3] = 1.0

        def place(arm_part: bool) -> None:
            for k, (pk, role, carry) in enumerate(self.chain_steps):
                if self.arm_chain[k] != arm_part:
                    continue
                if pk >= 0:
                    inherited = pose[:, pk] @ self.rel[k]   # the pose with an identity basis
                else:
                    inherited = np.broadcast_to(self.rel[k], (n, 4, 4))   # a root bone: its rest matrix
                if role is not None:
                    pose[:, k, :3, :3] = targets_rot[role] @ carry
                    pose[:, k, :3, 3] = inherited[..., :3, 3]
                elif passive is not None:
                    pose[:, k] = inherited @ passive[:, self.passive_slot[k]]
                else:
                    pose[:, k] = inherited

        place(False)   # everything but the arms: spine, chest, neck, head, clavicles
        chest_k = self.chain_pos[self.role_index["chest"]]
        origin0 = np.einsum("nij,j->ni", pose[:, chest_k], self.origin_in_chest)[:, :3]
        shoulders = {}
        for s in SIDES:   # the upper arm's head where the in-between bones put it, in the torso frame
            k = self.upper_k[s]
            pk = self.chain_steps[k][0]
            head_k = (pose[:, pk] @ self.rel[k])[:, :3, 3] if pk >= 0 else np.broadcast_to(self.rel[k][:3, 3], (n, 3))
            shoulders[s] = np.einsum("nji,nj->ni", a_torso, head_k - origin0) / ms
        rig_arms = self.rig_arms(arms, shoulders)
        for s in SIDES:
            ra = rig_arms[s]
            targets_rot[f"{s}_upper_arm"] = a_torso @ ra.upper_arm_rot
            targets_rot[f"{s}_forearm"] = a_torso @ ra.forearm_rot
            targets_rot[f"{s}_hand"] = a_torso @ ra.hand_rot
        place(True)

        # The root's translation puts the point between the rig's shoulders where the torso sensor says it is.
        want = self.origin_rest + np.einsum("ij,nj->ni", K, torso.pos) * ms
        delta = want - origin0
        moved = pose[:, self.moves_with_root]
        moved[:, :, :3, 3] += delta[:, None, :]
        pose[:, self.moves_with_root] = moved

        # local = R_rest.T @ R_rest_parent @ R_pose_parent.T @ R_pose, all driven bones in one batch
        rot = pose[:, :, :3, :3]
        parent_rot = np.where(self.driven_has_parent[None, :, None, None], rot[:, self.driven_parent_k],
                              np.eye(3))
        local = self.driven_rest_factor @ np.swapaxes(parent_rot, -1, -2) @ rot[:, self.driven_k]
        quats = quaternion_from_matrix(local)
        rk = self.chain_pos[self.role_index["root"]]
        rp_ = g.parents[self.role_index["root"]]
        if rp_ < 0:
            basis_frame = np.broadcast_to(g.rest[self.role_index["root"], :3, :3], (n, 3, 3))
        else:
            basis_frame = (pose[:, self.chain_pos[rp_]] @ self.rel[rk])[:, :3, :3]
        root_loc = np.einsum("nji,nj->ni", basis_frame, delta)

        origin = want
        targets = {}
        for s in SIDES:
            ra = rig_arms[s]
            targets[f"{s}_elbow"] = origin + ms * np.einsum("nij,nj->ni", a_torso, ra.elbow)
            targets[f"{s}_hand"] = origin + ms * np.einsum("nij,nj->ni", a_torso, ra.hand)
        frames = targets_rot
        shoulder_pos = {s: pose[:, self.upper_k[s], :3, 3] for s in SIDES}
        return RigPose(self.driven_names, quats, root_loc, self.chain_names, pose, targets, rig_arms, frames,
                       origin, ms, shoulder_pos)




# --------------------------------------------------------------------------------------------------------------
# The whole path from sensor poses to bone rotations, for one live frame (N=1) or a whole take (the bake).

LIVE_PARTS_REQUIRED = ("torso", "right_hand", "left_hand")


@dataclass
class BodySolve:
    """Everything one solve produced, N frames: ``parts`` (transmitter frame), ``torso_frame`` (every part
    relative to the torso), ``arms`` (:func:`armnet.arms.solve_arms`, torso frame, user metres), ``torso`` and
    ``head`` (stage frame of ``anchor``), ``rig`` (the bone rotations; None without a rig) and ``t`` (N,) seconds
    or None."""

    anchor: Poses
    parts: dict[str, Poses]
    torso_frame: dict[str, Poses]
    arms: dict[str, ArmPoses]
    torso: Poses
    head: Poses | None
    rig: RigPose | None
    t: np.ndarray | None


def solve_body(solver: RigSolver | None, sensor_poses: dict[int, Poses], calibration, predictor,
               anchor: Poses | None = None, t: np.ndarray | None = None,
               passive: np.ndarray | None = None) -> BodySolve:
    """Sensor poses by station (transmitter frame, metres, N frames) -> bone rotations of ``solver``'s rig:
    :func:`armnet.body.part_poses` -> :func:`armnet.body.torso_frame` -> :func:`armnet.arms.solve_arms` (with
    ``predictor``; ``t`` (N,) seconds for temporal models, non-finite times are dropped) ->
    :meth:`RigSolver.solve` (``passive``: the in-between bones' local transforms, N or 1 frames, see
    :meth:`RigSolver.passive_locals`). ``anchor``: the stage frame (None: from the first frame's torso). The live
    session calls it once per frame, the bake once per take; ``armnet predict`` without a rig (``solver`` None:
    ``rig`` None)."""
    if solver is not None and all(len(p) == 1 for p in sensor_poses.values()):  # a live frame: plain floats
        return solve_one(solver, {s: (tuple(p.pos[0].tolist()), tuple(map(tuple, p.rot[0].tolist())))
                                  for s, p in sensor_poses.items()}, calibration, predictor, anchor, t, passive)
    parts = part_poses(sensor_poses, calibration)
    missing = [p for p in LIVE_PARTS_REQUIRED if p not in parts]
    if missing:
        raise ValueError(f"no {', '.join(missing)} sensor in the frame (stations {sorted(sensor_poses)})")
    if anchor is None:
        anchor = stage_anchor(parts["torso"][:1])
    if t is not None:
        t = np.asarray(t, float).reshape(-1)
        if not np.all(np.isfinite(t)):
            t = None
    tf = torso_frame(parts)
    names = getattr(predictor, "context_names", None)
    arms = solve_arms(tf, calibration.measurements, predictor, t=t,
                      up=room_up(parts["torso"]) if names and "up" in names else None)
    torso = to_stage(anchor, parts["torso"])
    head = to_stage(anchor, parts["head"]) if "head" in parts else None
    rig = solver.solve(torso, head, arms, passive) if solver is not None else None
    return BodySolve(anchor, parts, tf, arms, torso, head, rig, t)


def rig_on_passive(solver: RigSolver, body: BodySolve, passive: np.ndarray | None) -> BodySolve:
    """``body`` with only its rig stage solved again on the in-between bones' pose ``passive`` (see
    :meth:`RigSolver.solve`); the arms, and so a temporal network's state, are kept. Live applies a frame that the
    solver thread solved before the scene's in-between pose changed (a new scene frame of an animated rig)."""
    fs = body.__dict__.get("_frame_solver")
    if fs is not None:
        return fs.with_passive(body, passive)
    return replace(body, rig=solver.solve(body.torso, body.head, body.arms, passive))


def solve_one(solver: RigSolver, sensors: dict, calibration, predictor, anchor: Poses | None = None, t=None,
              passive: np.ndarray | None = None) -> BodySolve:
    """:func:`solve_body` of one frame given as plain floats (station -> (pos 3-tuple metres, rot rows),
    transmitter frame): :class:`armnet.small_body.FrameSolver`, kept on the solver per calibration."""
    from armnet.small_body import FrameSolver

    fs = solver.frame_solver
    if fs is None or fs.calibration is not calibration:
        fs = solver.frame_solver = FrameSolver(solver, calibration)
    if t is not None:
        t = float(t) if isinstance(t, (int, float)) else float(np.asarray(t, float).reshape(-1)[0])
        if not math.isfinite(t):
            t = None
    return fs.solve(sensors, predictor, anchor, t, passive)
