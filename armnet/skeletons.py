"""Skeleton conventions: which BVH joint plays which body role, and the anatomical frames of the bones.

A :class:`RigMap` names, for one skeleton convention, the joints ArmNet needs (roles below), the file unit in
metres and how many leading frames to skip. Presets cover the common conventions and are auto-detected by joint
name; anything else is a user JSON file of the same shape as :meth:`RigMap.to_dict`.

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
  neck and chest: true when the neck and head bones share the chest's local axes, as in every preset);
- hand: Y from the fingers toward the wrist (along the rest pose's hand, or forearm when there are no fingers),
  X toward the thumb edge of the palm on the left hand and away from it on the right (orthonormalised), Z = X x Y
  out of the palm.

These are computed once from the rest pose (every rotation zero, so each bone's global rotation there is the
identity): ``C = anatomical_rest``, and per frame ``anatomical = bone_global_rot @ C``.
"""

from __future__ import annotations

import json
import re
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
    unit_m: float = 0.01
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
        for side in SIDES:
            has_palm = (f"{side}_index" in self.joints and f"{side}_pinky" in self.joints) or (
                f"{side}_thumb" in self.joints) or side in self.thumb_axis
            if not has_palm:
                raise ValueError(f"rig map {self.name!r}: {side} hand needs index+pinky, thumb or thumb_axis")
        if not self.unit_m > 0 or self.skip_frames < 0:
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
    def from_dict(cls, d: dict) -> "RigMap":
        return cls(str(d.get("name", "custom")), {str(k): str(v) for k, v in d["joints"].items()},
                   float(d.get("unit_m", 0.01)), int(d.get("skip_frames", 0)),
                   {str(k): [float(x) for x in v] for k, v in d.get("thumb_axis", {}).items()})

    @classmethod
    def from_json(cls, path: str | Path) -> "RigMap":
        """A user-supplied mapping file (the shape of :meth:`to_dict`)."""
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
            return cls.from_dict(data)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}:{exc.lineno}: rig mapping is not valid JSON ({exc.msg})") from None
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{path}: rig mapping lacks or mistypes {exc}") from None


def _sided(core: dict[str, str], left: dict[str, str], right: dict[str, str]) -> dict[str, str]:
    joints = dict(core)
    joints.update({f"left_{k}": v for k, v in left.items()})
    joints.update({f"right_{k}": v for k, v in right.items()})
    return joints


def _mirror_names(side_map: dict[str, str], a: str, b: str) -> dict[str, str]:
    return {k: v.replace(a, b) for k, v in side_map.items()}


_MB_LEFT = {"shoulder": "LeftArm", "elbow": "LeftForeArm", "wrist": "LeftHand", "hand": "LeftFingerBase",
            "finger": "LeftHandIndex1", "thumb": "LThumb"}
_MIXAMO_LEFT = {"shoulder": "mixamorig:LeftArm", "elbow": "mixamorig:LeftForeArm", "wrist": "mixamorig:LeftHand",
                "finger": "mixamorig:LeftHandMiddle1", "index": "mixamorig:LeftHandIndex1",
                "pinky": "mixamorig:LeftHandPinky1"}
_CC_LEFT = {"shoulder": "CC_Base_L_Upperarm", "elbow": "CC_Base_L_Forearm", "wrist": "CC_Base_L_Hand",
            "finger": "CC_Base_L_Mid1", "index": "CC_Base_L_Index1", "pinky": "CC_Base_L_Pinky1"}
_DAZ_LEFT = {"shoulder": "lShldr", "elbow": "lForeArm", "wrist": "lHand", "finger": "lMid1", "index": "lIndex1",
             "pinky": "lPinky1"}

PRESETS: dict[str, RigMap] = {
    # Bandai Namco Research Motion: no fingers; the thumb edge is along the hand bone's +Z (left) / -Z (right),
    # checked on the relaxed standing frames (palms against the thighs) and the waves (palm forward).
    "bandai": RigMap(
        "bandai",
        _sided({"chest": "Chest", "neck": "Neck", "head": "Head"},
               {"shoulder": "UpperArm_L", "elbow": "LowerArm_L", "wrist": "Hand_L"},
               {"shoulder": "UpperArm_R", "elbow": "LowerArm_R", "wrist": "Hand_R"}),
        0.01, 0, {"left": [0.0, 0.0, 1.0], "right": [0.0, 0.0, -1.0]}),
    # CMU Daz-friendly conversion: frame 0 is an added T-pose and frames 1-7 blend from it.
    "cmu_daz": RigMap(
        "cmu_daz",
        _sided({"chest": "chest", "neck": "neck", "head": "head"}, _DAZ_LEFT,
               {k: "r" + v[1:] for k, v in _DAZ_LEFT.items()}),
        0.01, 8),
    # CMU MotionBuilder-friendly: LeftHand twists only, LeftFingerBase carries wrist flexion; 1 unit = 1/0.45 inch.
    "cmu_motionbuilder": RigMap(
        "cmu_motionbuilder",
        _sided({"chest": "Spine1", "neck": "Neck", "head": "Head"}, _MB_LEFT,
               {**_mirror_names(_MB_LEFT, "Left", "Right"), "thumb": "RThumb"}),
        INCH_M / 0.45, 0),
    "mixamo": RigMap(
        "mixamo",
        _sided({"chest": "mixamorig:Spine2", "neck": "mixamorig:Neck", "head": "mixamorig:Head"}, _MIXAMO_LEFT,
               _mirror_names(_MIXAMO_LEFT, "Left", "Right")),
        0.01, 0),
    "character_creator": RigMap(
        "character_creator",
        _sided({"chest": "CC_Base_Spine02", "neck": "CC_Base_NeckTwist01", "head": "CC_Base_Head"}, _CC_LEFT,
               _mirror_names(_CC_LEFT, "_L_", "_R_")),
        0.01, 0),
}

_NAMESPACE = re.compile(r"^[^:]*:")


def _canonical(name: str) -> str:
    """Joint names compared without namespaces (``mixamorig1:LeftArm``, ``mixamorig:LeftArm`` and ``LeftArm``
    are one joint); the presets' other joints tell the conventions apart."""
    return _NAMESPACE.sub("", name)


def resolve(rig: RigMap, motion: BvhMotion) -> RigMap:
    """``rig`` with joint names as spelled in ``motion``; ValueError naming the file and the missing joints."""
    by_canon = {_canonical(n): n for n, end in zip(motion.names, motion.is_end) if not end}
    joints, missing = {}, []
    for role, name in rig.joints.items():
        actual = by_canon.get(_canonical(name))
        if actual is None:
            missing.append(f"{role}={name}")
        else:
            joints[role] = actual
    if missing:
        raise ValueError(f"{motion.path}: rig {rig.name!r} needs joints not in the file: {', '.join(missing)}")
    return RigMap(rig.name, joints, rig.unit_m, rig.skip_frames, rig.thumb_axis)


def detect(motion: BvhMotion) -> RigMap:
    """The preset whose joints are all in ``motion``, resolved to its spelling; ValueError when none fits."""
    for rig in PRESETS.values():
        try:
            return resolve(rig, motion)
        except ValueError:
            continue
    raise ValueError(f"{motion.path}: no skeleton preset ({', '.join(PRESETS)}) matches its joints; "
                     "give a rig mapping JSON (see armnet.skeletons.RigMap)")


def rig_for(motion: BvhMotion, rig: RigMap | str | Path | None = None) -> RigMap:
    """The resolved rig map: auto-detected (None), a preset name, a JSON mapping path or a RigMap."""
    if rig is None:
        return detect(motion)
    if isinstance(rig, RigMap):
        return resolve(rig, motion)
    if str(rig) in PRESETS:
        return resolve(PRESETS[str(rig)], motion)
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
    chest = frame_from_axes(at("neck") - at("chest"), left_right)
    head = frame_from_axes(at("head") - at("neck"), left_right)
    hand = {side: _hand_rest_frame(motion, rig, side, rest) for side in SIDES}
    for name, m in [("chest", chest), ("head", head)] + [(f"{s} hand", hand[s]) for s in SIDES]:
        if abs(np.linalg.det(m) - 1.0) > 1e-6:
            raise ValueError(f"{motion.path}: degenerate rest pose for the {name} frame (joints coincide)")
    return AnatomicalOffsets(chest, head, hand)


def _hand_rest_frame(motion: BvhMotion, rig: RigMap, side: str, rest: np.ndarray) -> np.ndarray:
    at = lambda role: rest[motion.index(rig.joint(f"{side}_{role}"))]  # noqa: E731
    wrist = at("wrist")
    tip = at("finger") if rig.joint(f"{side}_finger") else None
    if tip is None or np.linalg.norm(tip - wrist) < 1e-9:
        tip = 2 * wrist - at("elbow")  # along the forearm
    y = wrist - tip
    if rig.joint(f"{side}_index") and rig.joint(f"{side}_pinky"):
        thumb_dir = at("index") - at("pinky")
    elif rig.joint(f"{side}_thumb"):
        thumb_dir = at("thumb") - wrist
    else:
        thumb_dir = np.asarray(rig.thumb_axis[side], dtype=float)  # rest global rotation is the identity
    return frame_from_axes(y, thumb_dir if side == "left" else -thumb_dir)
