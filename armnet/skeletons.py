"""Skeleton conventions: which BVH joint plays which body role, and the anatomical frames of the bones.

A :class:`RigMap` names, for one skeleton, the joints ArmNet needs (roles below), the file unit in metres and how
many leading frames to skip. The joints of the common conventions are found through the one naming table
(:mod:`armnet.rig_names`), with the few facts names cannot give (:data:`BVH_SPECIFICS`); anything else is a user
JSON file of the same shape as :meth:`RigMap.to_dict`.

Roles: ``chest`` (torso sensor site), ``neck``, ``head``; per side (``left_``/``right_`` prefix) ``shoulder`` (the
upper-arm bone's joint), ``elbow``, ``wrist`` (joint at the wrist), optional ``hand`` (bone whose rotation is the
hand's, default the wrist joint), ``finger`` (a joint along the hand's long axis, e.g. the middle-finger base),
``index`` and ``pinky`` (finger bases; pinky -> index points to the thumb side) or ``thumb``. A rig without fingers
gives ``thumb_axis``: the direction from the palm's little-finger edge to its thumb edge, in the hand bone's local
frame.

A user mapping (``--rig my_rig.json``), here for a rig without finger joints::

    {"name": "my_rig", "unit_m": 0.01, "skip_frames": 0,
     "joints": {"chest": "Spine3", "neck": "Neck", "head": "Head",
                "left_shoulder": "L_UpArm", "left_elbow": "L_LowArm", "left_wrist": "L_Hand",
                "right_shoulder": "R_UpArm", "right_elbow": "R_LowArm", "right_wrist": "R_Hand"},
     "thumb_axis": {"left": [0, 0, 1], "right": [0, 0, -1]}}

Anatomical frames (the same on every rig, so a sensor pose means the same on every skeleton): X to the subject's
left, Y up, Z forward when the subject stands in the anatomical position: arms hanging, palms facing forward,
thumbs pointing away from the body (as ``armnet.ik.forearm_frame`` assumes).

- chest/torso: Y from the chest joint toward the neck, X from the right shoulder toward the left (orthonormalised);
- head: Y from the neck toward the head, X as the chest's (so the rest pose must hold the head in line with the
  neck and chest: true when the neck and head bones share the chest's local axes, as in every common skeleton);
- hand: Y from the fingers toward the wrist (along the rest pose's hand, or forearm when there are no fingers),
  X toward the thumb edge of the palm on the left hand and away from it on the right (orthonormalised), Z = X x Y
  out of the palm.

These are computed once from the rest pose (every rotation zero, so each bone's global rotation there is the
identity): ``C = anatomical_rest``, and per frame ``anatomical = bone_global_rot @ C``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armnet.bvh import BvhMotion, rest_positions
from armnet.rotations import frame_from_axes

SIDES = ("left", "right")
CORE_ROLES = ("chest", "neck", "head")
SIDE_ROLES = ("shoulder", "elbow", "wrist")
OPTIONAL_SIDE_ROLES = ("hand", "finger", "index", "pinky", "thumb")
INCH_M = 0.0254


@dataclass
class RigMap:
    """Joint names for the roles ArmNet needs, the file unit in metres and leading frames to skip."""

    name: str
    joints: dict[str, str]
    unit_m: float | None = 0.01   # None: from the skeleton's proportions (:func:`unit_from_skeleton`)
    skip_frames: int = 0
    thumb_axis: dict[str, list[float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [r for r in self.required_roles() if r not in self.joints]
        if missing:
            raise ValueError(f"rig map {self.name!r}: missing roles {missing}")
        unknown = set(self.joints) - set(self.required_roles()) - {
            f"{s}_{r}" for s in SIDES for r in OPTIONAL_SIDE_ROLES}
        if unknown:
            raise ValueError(f"rig map {self.name!r}: unknown roles {sorted(unknown)}")
        if (self.unit_m is not None and not self.unit_m > 0) or self.skip_frames < 0:
            raise ValueError(f"rig map {self.name!r}: unit_m must be > 0 and skip_frames >= 0")

    @staticmethod
    def required_roles() -> list[str]:
        return list(CORE_ROLES) + [f"{s}_{r}" for s in SIDES for r in SIDE_ROLES]

    def joint(self, role: str) -> str | None:
        """The joint for ``role``; the hand bone defaults to the wrist joint."""
        if role.endswith("_hand") and role not in self.joints:
            return self.joints[role.replace("_hand", "_wrist")]
        return self.joints.get(role)

    def to_dict(self) -> dict:
        return {"name": self.name, "joints": dict(self.joints), "unit_m": self.unit_m,
                "skip_frames": self.skip_frames, "thumb_axis": {k: list(v) for k, v in self.thumb_axis.items()}}

    @classmethod
    def from_dict(cls, d: dict, where: str = "rig mapping") -> "RigMap":
        """From the shape of :meth:`to_dict`; ValueError starting with ``where`` for anything else."""
        if not isinstance(d, dict):
            raise ValueError(f"{where}: must be a JSON object with 'joints', not a {type(d).__name__}")
        joints = d.get("joints")
        if joints is None and "bones" in d:   # a bone-map preset from the Rig panel (armnet.rig_names)
            from armnet.rig_names import BVH_JOINT_ROLES, bone_map_from_dict

            joints = {BVH_JOINT_ROLES[r]: b for r, b in bone_map_from_dict(d, where).items() if r in BVH_JOINT_ROLES}
            d = dict(d, unit_m=d.get("unit_m"))
        if not isinstance(joints, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                                   for k, v in joints.items()):
            raise ValueError(f"{where}: 'joints' must be an object of role -> joint name (strings)")
        unit, skip = d.get("unit_m", 0.01), d.get("skip_frames", 0)
        if unit is not None and (isinstance(unit, bool) or not isinstance(unit, (int, float))
                                 or not (np.isfinite(unit) and unit > 0)):
            raise ValueError(f"{where}: unit_m must be a positive number of metres (or null: from the "
                             f"skeleton), not {unit!r}")
        if isinstance(skip, bool) or not isinstance(skip, int) or skip < 0:
            raise ValueError(f"{where}: skip_frames must be a whole number >= 0, not {skip!r}")
        thumb = d.get("thumb_axis", {})
        if not isinstance(thumb, dict) or not all(
                isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                            for x in v) for v in thumb.values()):
            raise ValueError(f"{where}: thumb_axis must map a side to three numbers")
        name = d.get("name", "custom")
        try:
            return cls(str(name), dict(joints), None if unit is None else float(unit), int(skip),
                       {str(k): [float(x) for x in v] for k, v in thumb.items()})
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    @classmethod
    def from_json(cls, path: str | Path) -> "RigMap":
        """A user-supplied mapping file (the shape of :meth:`to_dict`); ValueError naming the file for anything
        that is not one (not UTF-8, not JSON, nested too deep, wrong shapes or values)."""
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: rig mapping is not UTF-8 text ({exc.reason})") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}:{exc.lineno}: rig mapping is not valid JSON ({exc.msg})") from None
        except RecursionError:
            raise ValueError(f"{path}: rig mapping is nested too deeply") from None
        except OSError as exc:
            raise ValueError(f"{path}: cannot read the rig mapping ({exc.strerror})") from None
        return cls.from_dict(data, str(path))


#: What the naming table (:mod:`armnet.rig_names`, the one place for joint names) cannot say about a BVH
#: skeleton, per convention: the file unit in metres (otherwise from the skeleton's proportions), leading frames
#: to skip, and for hands without fingers the thumb edge of the palm in the hand bone's frame.
BVH_SPECIFICS: dict[str, dict] = {
    # Bandai Namco Research Motion: centimetres; no fingers: the thumb edge is along the hand bone's +Z (left) /
    # -Z (right), checked on the relaxed standing frames (palms against the thighs) and the waves (palm forward).
    "bandai": {"unit_m": 0.01, "thumb_axis": {"left": [0.0, 0.0, 1.0], "right": [0.0, 0.0, -1.0]}},
    # Daz (the CMU Daz-friendly conversion): centimetres; frame 0 is an added T-pose and frames 1-7 blend from it.
    "daz": {"unit_m": 0.01, "skip_frames": 8},
}


def resolve(rig: RigMap, motion: BvhMotion) -> RigMap:
    """``rig`` with joint names as spelled in ``motion`` (a namespace such as ``mixamorig1:`` ignored); ValueError
    naming the file and the missing joints."""
    from armnet.rig_names import normalise

    by_norm = {}
    for n, end in zip(motion.names, motion.is_end):
        if not end:
            by_norm.setdefault(n.casefold(), n)
            by_norm.setdefault(normalise(n), n)
    joints, missing = {}, []
    for role, name in rig.joints.items():
        actual = by_norm.get(name.casefold(), by_norm.get(normalise(name)))
        if actual is None:
            missing.append(f"{role}={name}")
        else:
            joints[role] = actual
    if missing:
        raise ValueError(f"{motion.path}: rig {rig.name!r} needs joints not in the file: {', '.join(missing)}")
    unit = rig.unit_m if rig.unit_m is not None else skeleton_unit(motion, joints)
    return RigMap(rig.name, joints, unit, rig.skip_frames, rig.thumb_axis)


def skeleton_unit(motion: BvhMotion, joints: dict[str, str]) -> float:
    """:func:`unit_from_skeleton` of ``motion``'s rest pose for resolved ``joints`` (role -> joint name)."""
    rest = rest_positions(motion, 1.0)
    at = lambda role: rest[motion.index(joints[role])]  # noqa: E731
    arm = np.mean([np.linalg.norm(at(f"{s}_elbow") - at(f"{s}_shoulder")) +
                   np.linalg.norm(at(f"{s}_wrist") - at(f"{s}_elbow")) for s in SIDES])
    return unit_from_skeleton(motion.path, 0.5 * np.linalg.norm(at("left_shoulder") - at("right_shoulder")), arm)


def detect(motion: BvhMotion, only: str | None = None) -> RigMap:
    """The skeleton's convention from the one naming table (:func:`armnet.rig_names.detect`, by names, affixes
    and chain structure; ``only``: that convention), its joints as spelled in ``motion``, with the convention's
    :data:`BVH_SPECIFICS` and otherwise the unit from the skeleton's proportions (:func:`unit_from_skeleton`);
    ValueError when nothing fits."""
    rig, det = detect_by_table(motion, only)
    if rig is None:
        raise ValueError(f"{motion.path}: no naming convention fits its joints (nearest: {det.describe()}); "
                         "give a rig mapping JSON (see armnet.skeletons.RigMap)")
    return rig


#: File units a skeleton's proportions are snapped to (metres per unit): m, cm, mm, inch, CMU ASF (1/0.45 inch).
KNOWN_UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": INCH_M, "ASF unit": INCH_M / 0.45}
ADULT_ARM_M = 0.55   # shoulder -> wrist of an adult
ADULT_SHOULDER_RATIO = (0.15, 0.75)   # shoulder half-width over shoulder -> wrist


def unit_from_skeleton(path, shoulder_half_width: float, arm: float) -> float:
    """The file unit (metres) from a skeleton's rest proportions in file units: its arm (shoulder -> wrist) taken
    as an adult's, snapped to the nearest known unit (:data:`KNOWN_UNITS_M`); ValueError naming the file when
    the proportions are not a person's or the size fits no known unit."""
    if not arm > 0 or not np.isfinite(arm):
        raise ValueError(f"{path}: the arms have no length in the rest pose")
    ratio = shoulder_half_width / arm
    if not ADULT_SHOULDER_RATIO[0] <= ratio <= ADULT_SHOULDER_RATIO[1]:
        raise ValueError(f"{path}: implausible proportions: shoulder half-width is {ratio:.2f} of the arm's "
                         f"length (a person: {ADULT_SHOULDER_RATIO[0]}-{ADULT_SHOULDER_RATIO[1]})")
    guess = ADULT_ARM_M / arm
    name, unit = min(KNOWN_UNITS_M.items(), key=lambda kv: abs(np.log(kv[1] / guess)))
    if abs(np.log(unit / guess)) > np.log(1.6):
        raise ValueError(f"{path}: the arm is {arm:.4g} file units long: no known unit (m, cm, mm, inch, ASF) "
                         "makes that a person's; give unit_m in a rig mapping JSON")
    return unit


def detect_by_table(motion: BvhMotion, only: str | None = None):
    """(RigMap or None, the detection) from the one naming table (:mod:`armnet.rig_names`) and the file's
    hierarchy."""
    from armnet import rig_names

    joints_only = [n for n, end in zip(motion.names, motion.is_end) if not end]
    parents = {n: (motion.names[p] if p >= 0 else None) for n, p, end in
               zip(motion.names, motion.parents, motion.is_end) if not end}
    det = rig_names.detect(joints_only, parents, only)
    if det.missing or "neck" not in det.mapping:
        return None, det
    m = det.mapping
    joints = {"chest": m["chest"], "neck": m["neck"], "head": m["head"]}
    for side in SIDES:
        joints.update({f"{side}_shoulder": m[f"{side}_upper_arm"], f"{side}_elbow": m[f"{side}_forearm"],
                       f"{side}_wrist": m[f"{side}_hand"]})
        for role, key in (("hand_bone", "hand"), ("finger", "finger"), ("index", "index"), ("pinky", "pinky"),
                          ("thumb", "thumb")):
            if m.get(f"{side}_{role}"):
                joints[f"{side}_{key}"] = m[f"{side}_{role}"]
    facts = BVH_SPECIFICS.get(det.convention, {})
    unit = facts.get("unit_m") or skeleton_unit(motion, joints)
    # no fingers and no thumb axis: the palm from the rest pose (_hand_rest_frame)
    return RigMap(det.convention, joints, unit, facts.get("skip_frames", 0), facts.get("thumb_axis", {})), det


def rig_for(motion: BvhMotion, rig: RigMap | str | Path | None = None) -> RigMap:
    """The resolved rig map: auto-detected (None), a naming convention's name (``daz``, ``mixamo``, ... of
    :data:`armnet.rig_names.CONVENTIONS`), a JSON mapping path or a RigMap."""
    from armnet.rig_names import CONVENTIONS

    if rig is None:
        return detect(motion)
    if isinstance(rig, RigMap):
        return resolve(rig, motion)
    if str(rig) in {c.name for c in CONVENTIONS}:
        return detect(motion, str(rig))
    return resolve(RigMap.from_json(rig), motion)


@dataclass
class AnatomicalOffsets:
    """Constant rotations ``C`` (3,3) per bone mapping the bone's local frame to the anatomical frame."""

    chest: np.ndarray
    head: np.ndarray
    hand: dict[str, np.ndarray]


def anatomical_offsets(motion: BvhMotion, rig: RigMap) -> AnatomicalOffsets:
    """The per-bone constants from the rest pose (see the module docstring); ``rig`` must be resolved."""
    rest = rest_positions(motion, 1.0)
    at = lambda role: rest[motion.index(rig.joint(role))]  # noqa: E731
    left_right = at("left_shoulder") - at("right_shoulder")
    neck = _neck_point(motion, rig, rest)
    chest = frame_from_axes(neck - at("chest"), left_right)
    head = frame_from_axes(at("head") - neck, left_right)
    hand = {side: _hand_rest_frame(motion, rig, side, rest) for side in SIDES}
    for name, m in [("chest", chest), ("head", head)] + [(f"{s} hand", hand[s]) for s in SIDES]:
        if abs(np.linalg.det(m) - 1.0) > 1e-6:
            raise ValueError(f"{motion.path}: degenerate rest pose for the {name} frame (joints coincide)")
    return AnatomicalOffsets(chest, head, hand)


def _neck_point(motion: BvhMotion, rig: RigMap, rest: np.ndarray) -> np.ndarray:
    """The neck joint's rest position, or when it sits on the chest joint (CMU ASF's lowerneck) the next joint
    toward the head that does not."""
    chest, neck = motion.index(rig.joint("chest")), motion.index(rig.joint("neck"))
    path = [motion.index(rig.joint("head"))]
    while path[-1] not in (chest, -1):
        path.append(int(motion.parents[path[-1]]))
    path = path[::-1]   # chest ... head
    start = path.index(neck) if neck in path else len(path) - 1
    scale = max(float(np.abs(rest).max()), 1e-12)
    for j in path[start:]:
        if np.linalg.norm(rest[j] - rest[chest]) > 1e-6 * scale:
            return rest[j]
    return rest[neck]


def _hand_rest_frame(motion: BvhMotion, rig: RigMap, side: str, rest: np.ndarray) -> np.ndarray:
    at = lambda role: rest[motion.index(rig.joint(f"{side}_{role}"))]  # noqa: E731
    at_joint = lambda name: rest[motion.index(name)]  # noqa: E731
    wrist = at("wrist")
    tip = at("finger") if rig.joint(f"{side}_finger") else None
    if tip is None or np.linalg.norm(tip - wrist) < 1e-9:
        tip = 2 * wrist - at("elbow")  # along the forearm
    y = wrist - tip
    if rig.joint(f"{side}_index") and rig.joint(f"{side}_pinky"):
        thumb_dir = at("index") - at("pinky")
    elif rig.joint(f"{side}_thumb"):
        thumb = at("thumb")
        if np.linalg.norm(thumb - wrist) < 1e-9:   # a thumb joint at the wrist (CMU ASF): along its child
            j = motion.index(rig.joint(f"{side}_thumb"))
            kids = [k for k, p in enumerate(motion.parents) if p == j]
            thumb = rest[kids[0]] if kids else thumb
        thumb_dir = thumb - wrist
    elif side in rig.thumb_axis:
        thumb_dir = np.asarray(rig.thumb_axis[side], dtype=float)  # rest global rotation is the identity
    else:   # no fingers and no axis: the palm faces down in the rest pose (thumbs forward), as armnet.rig_pose
        left = at_joint(rig.joint("left_shoulder")) - at_joint(rig.joint("right_shoulder"))
        thumb_dir = np.cross(left, _neck_point(motion, rig, rest) - at_joint(rig.joint("chest")))
    return frame_from_axes(y, thumb_dir if side == "left" else -thumb_dir)
