"""Turning ArmNet's body and arm poses into pose-bone rotations of a character rig (pure numpy; no bpy).

The add-on reads a rig's rest pose into :class:`RigGeometry` (bone names, parents, rest matrices in armature
space, i.e. Blender's ``Bone.matrix_local``) and a role mapping (:mod:`armnet.rig_names`); :class:`RigSolver` then
turns frames of torso/head poses and :class:`armnet.arms.ArmPoses` into local pose quaternions (Blender's
``PoseBone.rotation_quaternion``, w first) and a root location, vectorised over N frames. The same call serves
one live frame and a whole take for the bake.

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
  rest @ basis`` with the default inherit flags). Bones between driven ones keep their rest (basis identity).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armnet.arms import ArmPoses, solve_arm
from armnet.body import SIDES, Measurements
from armnet.ik import forearm_frame, mirror_points, mirror_rotations, upper_arm_frame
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
    ``targets``: armature-space positions the rig should reach: ``{side}_elbow`` / ``{side}_hand`` (N,3)."""

    bones: list[str]
    quats: np.ndarray
    root_location: np.ndarray
    chain: list[str]
    pose: np.ndarray
    targets: dict[str, np.ndarray]
    arms: dict[str, ArmPoses]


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
                raise RigError(f"{mapping[f'{side}_upper_arm']} does not hang from the chest bone {mapping['chest']}")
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
        left = sh["left"] - sh["right"]
        if np.linalg.norm(left) < 1e-9:
            raise RigError("the rig's shoulders coincide")
        left = normalize(left)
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
        self.rel = np.stack([np.linalg.inv(g.rest[g.parents[b]]) @ g.rest[b] if g.parents[b] >= 0 else g.rest[b]
                             for b in self.chain])
        root = idx["root"]
        self.moves_with_root = np.array([b == root or root in g.ancestors(b) for b in self.chain])
        self.origin_in_chest = np.linalg.inv(g.rest[chest]) @ np.append(self.origin_rest, 1.0)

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
    def rig_arms(self, arms: dict[str, ArmPoses]) -> dict[str, ArmPoses]:
        """armnet's arms (torso frame) solved again on the rig's shoulders and lengths (user metric)."""
        out = {}
        for s in SIDES:
            a = arms[s]
            if s == "right":
                hand = Poses(a.hand, a.hand_rot)
                out[s] = solve_arm(hand, self.rig_measurements[s], a.elbow)
            else:
                hand = Poses(mirror_points(a.hand), mirror_rotations(a.hand_rot))
                r = solve_arm(hand, self.rig_measurements[s], mirror_points(a.elbow))
                out[s] = ArmPoses(mirror_points(r.shoulder), mirror_points(r.elbow), mirror_points(r.hand),
                                  mirror_points(r.elbow_pred), mirror_rotations(r.upper_arm_rot),
                                  mirror_rotations(r.forearm_rot), mirror_rotations(r.hand_rot), r.reachable)
        return out

    def solve(self, torso: Poses, head: Poses | None, arms: dict[str, ArmPoses]) -> RigPose:
        """``torso``/``head``: part poses in the stage frame (N); ``arms``: :func:`armnet.arms.solve_arms`
        output (torso frame, user metres). Returns the local pose of every driven bone."""
        g, K, ms = self.geometry, self.K, self.motion_scale
        n = len(torso)
        a_torso = K @ torso.rot                                    # torso anatomical frame, armature space
        a_head = K @ head.rot if head is not None else a_torso
        rig_arms = self.rig_arms(arms)
        targets_rot = {"chest": a_torso, "head": a_head}
        for s in SIDES:
            ra = rig_arms[s]
            targets_rot[f"{s}_upper_arm"] = a_torso @ ra.upper_arm_rot
            targets_rot[f"{s}_forearm"] = a_torso @ ra.forearm_rot
            targets_rot[f"{s}_hand"] = a_torso @ ra.hand_rot
        R = len(self.chain)
        pose = np.zeros((n, R, 4, 4))
        pose[:, :, 3, 3] = 1.0
        for k, b in enumerate(self.chain):
            rest = g.rest[b]
            p = g.parents[b]
            role = self.role_of.get(b)
            if p >= 0:
                inherited = pose[:, self.chain_pos[p]] @ self.rel[k]   # the pose with an identity basis
            else:
                inherited = np.broadcast_to(rest, (n, 4, 4))
            if role in targets_rot:
                pose[:, k, :3, :3] = targets_rot[role] @ self.rest_frames[role].T @ rest[:3, :3]
                pose[:, k, :3, 3] = inherited[:, :3, 3]
            else:
                pose[:, k] = inherited

        # The root's translation puts the point between the rig's shoulders where the torso sensor says it is.
        chest_k = self.chain_pos[self.role_index["chest"]]
        origin0 = np.einsum("nij,j->ni", pose[:, chest_k], self.origin_in_chest)[:, :3]
        want = self.origin_rest + np.einsum("ij,nj->ni", K, torso.pos) * ms
        delta = want - origin0
        moved = pose[:, self.moves_with_root]
        moved[:, :, :3, 3] += delta[:, None, :]
        pose[:, self.moves_with_root] = moved

        driven_q = []
        for b in self.driven_bones:
            k = self.chain_pos[b]
            p = g.parents[b]
            rest = g.rest[b]
            if p < 0:
                local = rest[:3, :3].T @ pose[:, k, :3, :3]
            else:
                pp = pose[:, self.chain_pos[p], :3, :3]
                local = (rest[:3, :3].T @ g.rest[p, :3, :3]) @ np.swapaxes(pp, 1, 2) @ pose[:, k, :3, :3]
            driven_q.append(quaternion_from_matrix(local))
        quats = np.stack(driven_q, axis=1)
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
        return RigPose([g.names[b] for b in self.driven_bones], quats, root_loc,
                       [g.names[b] for b in self.chain], pose, targets, rig_arms)


# --------------------------------------------------------------------------------------------------------------
# One live frame in plain Python floats. numpy's per-call overhead (microseconds per tiny array op, far more for
# np.cross) dominates a single frame, so the live tick uses this scalar transcription of exactly the same math:
# armnet.body.part_poses -> torso_frame -> armnet.arms.solve_arms (IK correction, place_hand) -> RigSolver.solve.
# tests/blender/test_rig_pose.py checks it against the vectorised path frame by frame.

def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(a, k):
    return (a[0] * k, a[1] * k, a[2] * k)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a):
    return (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]) ** 0.5


def _unit(a):
    n = _norm(a)
    return (a[0] / n, a[1] / n, a[2] / n) if n > 1e-12 else (0.0, 0.0, 0.0)


def _mv(m, v):  # m: rows
    return (m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2])


def _mtv(m, v):  # m.T @ v
    return (m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
            m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
            m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2])


def _mm(a, b):
    b0, b1, b2 = b
    return tuple((r[0] * b0[0] + r[1] * b1[0] + r[2] * b2[0],
                  r[0] * b0[1] + r[1] * b1[1] + r[2] * b2[1],
                  r[0] * b0[2] + r[1] * b1[2] + r[2] * b2[2]) for r in a)


def _t(m):
    return ((m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1]), (m[0][2], m[1][2], m[2][2]))


def _cols(x, y, z):
    return ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]))


def _col(m, j):
    return (m[0][j], m[1][j], m[2][j])


def _mirror_m(m):  # M R M, M = diag(-1, 1, 1)
    return ((m[0][0], -m[0][1], -m[0][2]), (-m[1][0], m[1][1], m[1][2]), (-m[2][0], m[2][1], m[2][2]))


def _mirror_p(p):
    return (-p[0], p[1], p[2])


def _quat_matrix(q):
    n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) ** 0.5
    if n <= 1e-12:
        w, x, y, z = 0.0, 0.0, 0.0, 0.0
    else:
        w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _matrix_quat(r):
    """As armnet.rotations.quaternion_from_matrix (largest-candidate branch, q0 >= 0)."""
    m00, m11, m22 = r[0][0], r[1][1], r[2][2]
    t = (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22)
    k = max(range(4), key=t.__getitem__)
    s = max(t[k], 1e-12) ** 0.5 * 2.0
    if k == 0:
        q = (s / 4, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif k == 1:
        q = ((r[2][1] - r[1][2]) / s, s / 4, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif k == 2:
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, s / 4, (r[1][2] + r[2][1]) / s)
    else:
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, s / 4)
    n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) ** 0.5
    q = tuple(c / n for c in q) if n > 1e-12 else (0.0, 0.0, 0.0, 0.0)
    return tuple(-c for c in q) if q[0] < 0 else q


def _rotate_about(v, axis, angle):
    import math

    x, y, z = _unit(axis)
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    m = ((c + x * x * C, x * y * C - z * s, x * z * C + y * s),
         (y * x * C + z * s, c + y * y * C, y * z * C - x * s),
         (z * x * C - y * s, z * y * C + x * s, c + z * z * C))
    return _mv(m, v)


def _cross_safe_axis(a, b, fallback=(0.0, 0.0, -1.0), second=(1.0, 0.0, 0.0)):
    n = _cross(a, b)
    if _norm(n) > 1e-9:
        return _unit(n)
    alt = _cross(b, fallback)
    if _norm(alt) <= 1e-6:
        alt = _cross(b, second)
    return _unit(alt)


def _ik_correct(s, elbow_pred, hand, ua, fa):
    """armnet.ik.ik_correct for one frame."""
    import math

    sh = _sub(hand, s)
    dist = _norm(sh)
    axis = _unit(sh) if dist > 1e-12 else (0.0, -1.0, 0.0)
    lo, hi = abs(ua - fa), ua + fa
    d = min(max(dist, max(lo, 1e-9)), hi)
    cos_t = min(max((d * d + ua * ua - fa * fa) / (2.0 * d * ua), -1.0), 1.0)
    theta = math.acos(cos_t)
    u = _unit(_sub(elbow_pred, s))
    if u == (0.0, 0.0, 0.0):
        u = _scale(axis, -1.0)
    theta_pred = math.acos(min(max(_dot(u, axis), -1.0), 1.0))
    normal = _cross_safe_axis(u, axis)
    return _add(s, _scale(_rotate_about(u, normal, theta_pred - theta), ua))


def _place_hand(elbow, hand, fa):
    return _add(elbow, _scale(_unit(_sub(hand, elbow)), fa))


def _forearm_frame(elbow, hand, hand_rot):
    y = _unit(_sub(elbow, hand))
    zh, xh = _col(hand_rot, 2), _col(hand_rot, 0)
    x = _cross(y, zh)
    if _norm(x) < 1e-6:
        x = _sub(xh, _scale(y, _dot(xh, y)))
    x = _unit(x)
    return _cols(x, y, _cross(x, y))


def _upper_arm_frame(s, elbow, hand, forearm_rot):
    y = _unit(_sub(s, elbow))
    es = _sub(elbow, s)
    x = _cross(_sub(hand, elbow), es)
    if _norm(x) < 1e-6 * _dot(es, es):
        x = _col(forearm_rot, 0)
    x = _unit(_sub(x, _scale(y, _dot(x, y))))
    return _cols(x, y, _cross(x, y))


def _tup(m) -> tuple:
    m = np.asarray(m, float)
    return tuple(tuple(float(v) for v in row) for row in m) if m.ndim == 2 else tuple(float(v) for v in m)


class FastFrameSolver:
    """The live path for one frame, scalar: sensor poses (transmitter frame, metres) of the calibrated stations
    -> local pose quaternions of the rig's driven bones and the root location. ``predictor`` is any
    :class:`armnet.arms.Predictor` (called once per arm with (1,3)/(1,3,3) arrays, as solve_arms does)."""

    def __init__(self, solver: RigSolver, calibration, anchor: Poses):
        self.solver = solver
        self.calibration = calibration
        self.meas = calibration.measurements
        self.parts = {}
        for station, part in calibration.stations.items():
            off = calibration.offset(part)
            corr = np.asarray(calibration.torso_correction) if part == "torso" else np.eye(3)
            self.parts[station] = (part, _tup(corr @ off.axes), _tup(off.offset_m))
        self.anchor_rt = _t(_tup(anchor.rot[0]))
        self.anchor_p = _tup(anchor.pos[0])
        m = self.meas
        self.user = (_tup(m.shoulder), float(m.upper_arm_m), float(m.forearm_m))
        self.rig = {s: (_tup(rm.shoulder), float(rm.upper_arm_m), float(rm.forearm_m))
                    for s, rm in solver.rig_measurements.items()}
        g = solver.geometry
        self.K = _tup(solver.K)
        self.ms = solver.motion_scale
        # per driven bone: C = A_rest^T R_rest (pose = T @ C) and the local-rotation factors
        self.C = {r: _tup(solver.rest_frames[r].T @ g.rest[solver.role_index[r], :3, :3])
                  for r in solver.rest_frames}
        self.bones = []  # (role, parent driven role or None, L = R_rest_b^T R_rest_p R_pose_p_rest-part, kind)
        idx = solver.role_index
        driven_set = {idx[r]: r for r in ("root", "chest", "head") + tuple(
            f"{s}_{a}" for s in SIDES for a in ARM_ROLES)}
        for b in solver.driven_bones:
            role = solver.role_of[b]
            rest_b = g.rest[b, :3, :3]
            # the nearest driven ancestor a: q_b = R_rest_b^T R_rest_a R_pose_a^T R_pose_b
            a = next((p for p in g.ancestors(b) if p in driven_set), None)
            if a is None:
                self.bones.append((role, None, _tup(rest_b.T)))
            else:
                self.bones.append((role, driven_set[a], _tup(rest_b.T @ g.rest[a, :3, :3])))
        self.rest_rot = {r: _tup(g.rest[idx[r], :3, :3]) for r in ("root",)}
        root = idx["root"]
        rp = g.parents[root]
        # the root's basis frame for its location: rest (no parent) or its parent's rest chain (kept at rest)
        self.root_basis = _tup(g.rest[root, :3, :3] if rp < 0 else
                               (g.rest[rp, :3, :3] @ (np.linalg.inv(g.rest[rp]) @ g.rest[root])[:3, :3]))
        chest = g.rest[idx["chest"]]
        self.chest_head = _tup(chest[:3, 3])
        self.chest_C = self.C["chest"]
        self.origin_in_chest = _tup((np.linalg.inv(chest) @ np.append(solver.origin_rest, 1.0))[:3])
        self.origin_rest = _tup(solver.origin_rest)
        self.head_in_chest = _tup((np.linalg.inv(chest) @ np.append(g.head(idx["head"]), 1.0))[:3])

    def solve(self, sensors: dict, predictor, t=None) -> dict:
        """``sensors``: station -> (pos (3,) metres, rot rows (3x3)), transmitter frame."""
        parts = {}
        for station, (p, r) in sensors.items():
            spec = self.parts.get(station)
            if spec is None:
                continue
            part, axes, off = spec
            rot = _mm(r, axes)
            parts[part] = (_add(p, _mv(rot, off)), rot)
        pt, rt = parts["torso"]
        rtt = _t(rt)
        rel = {name: (_mv(rtt, _sub(p, pt)), _mm(rtt, r)) for name, (p, r) in parts.items()}
        a_rt, a_p = self.anchor_rt, self.anchor_p
        torso_rot = _mm(a_rt, rt)
        torso_pos = _mv(a_rt, _sub(pt, a_p))
        head_rot = _mm(a_rt, parts["head"][1]) if "head" in parts else torso_rot
        A_t = _mm(self.K, torso_rot)
        targets = {"chest": A_t, "head": _mm(self.K, head_rot)}
        s_u, ua_u, fa_u = self.user
        out_arms = {}
        for side in SIDES:
            hp, hr = rel[f"{side}_hand"]
            if side == "left":
                hp, hr = _mirror_p(hp), _mirror_m(hr)
            pred = predictor.predict_elbow(np.array([hp]), np.array([hr]), self.meas, stream=side, t=t)
            e_pred = tuple(float(v) for v in np.asarray(pred, float).reshape(3))
            e1 = _ik_correct(s_u, e_pred, hp, ua_u, fa_u)
            h1 = _place_hand(e1, hp, fa_u)
            s_r, ua_r, fa_r = self.rig[side]
            e2 = _ik_correct(s_r, e1, h1, ua_r, fa_r)
            h2 = _place_hand(e2, h1, fa_r)
            fore = _forearm_frame(e2, h2, hr)
            upper = _upper_arm_frame(s_r, e2, h2, fore)
            if side == "left":
                fore, upper, hr = _mirror_m(fore), _mirror_m(upper), _mirror_m(hr)
                e1, e2, h2 = _mirror_p(e1), _mirror_p(e2), _mirror_p(h2)
            targets[f"{side}_upper_arm"] = _mm(A_t, upper)
            targets[f"{side}_forearm"] = _mm(A_t, fore)
            targets[f"{side}_hand"] = _mm(A_t, hr)
            out_arms[side] = {"elbow_user": e1, "elbow": e2, "hand": h2, "elbow_pred": e_pred}
        pose = {r: _mm(T, self.C[r]) for r, T in targets.items()}
        quats = []
        for role, parent, L in self.bones:
            if role == "root":
                quats.append((1.0, 0.0, 0.0, 0.0))
                continue
            if parent is None or parent == "root":
                # ancestors up to the root keep their rest rotation: R_pose_a = R_rest_a
                local = _mm(L, pose[role]) if parent is None else _mm(_mm(L, _t(self.rest_rot["root"])), pose[role])
            else:
                local = _mm(_mm(L, _t(pose[parent])), pose[role])
            quats.append(_matrix_quat(local))
        # root translation: the point between the rig's shoulders goes where the torso is
        origin0 = _add(self.chest_head, _mv(pose["chest"], self.origin_in_chest))
        want = _add(self.origin_rest, _scale(_mv(self.K, torso_pos), self.ms))
        delta = _sub(want, origin0)
        root_loc = _mtv(self.root_basis, delta)
        head_head = _add(_add(self.chest_head, _mv(pose["chest"], self.head_in_chest)), delta)
        return {"head_position": head_head, "quats": quats, "root_location": root_loc, "arms": out_arms, "torso_pos": torso_pos,
                "torso_rot": torso_rot, "head_rot": head_rot, "origin": want, "A_torso": A_t, "pose": pose,
                "parts": parts, "rel": rel}
