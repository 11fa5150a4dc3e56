"""Bone-name tables for mapping a character rig onto ArmNet's body roles (plain data plus a matcher; no bpy).

Roles (what the live solve drives or reads):

- ``root``: the top of the hierarchy that takes the torso sensor's translation (hips/pelvis).
- ``chest``: the spine bone the shoulders hang from; takes the torso sensor's rotation.
- ``head``: takes the head sensor's rotation. ``neck`` is only read (kept at rest).
- per side (``left_``/``right_``): ``upper_arm``, ``forearm``, ``hand`` (driven) and ``index``/``pinky`` (the first
  joints of those fingers, read only to find which way the palm faces in the rest pose).

A convention lists candidate names per role; ``{S}`` stands for the side token of that convention (e.g. ``L``/
``R``, ``Left``/``Right``). Matching is case-insensitive and ignores a namespace prefix such as ``mixamorig:`` or
``mixamorig1:``. :func:`detect` scores every convention against a rig's bone names and returns the best complete
mapping; the add-on shows it in the Rig panel where each role can be edited by hand.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

SIDES = ("left", "right")
SIDE_ROLES = ("upper_arm", "forearm", "hand", "index", "pinky")
CENTRE_ROLES = ("root", "chest", "neck", "head")
ROLES = CENTRE_ROLES + tuple(f"{side}_{role}" for side in SIDES for role in SIDE_ROLES)
#: Roles a mapping must have for the live solve to run.
REQUIRED = ("root", "chest", "head") + tuple(f"{s}_{r}" for s in SIDES for r in ("upper_arm", "forearm", "hand"))
#: Roles whose bones are written (the rest are read only).
DRIVEN = ("root", "chest", "head") + tuple(f"{s}_{r}" for s in SIDES for r in ("upper_arm", "forearm", "hand"))


@dataclass(frozen=True)
class Convention:
    name: str
    label: str
    sides: dict[str, str]                 # side -> token substituted for {S}
    roles: dict[str, tuple[str, ...]]     # role (without side) -> candidate names, first match wins


CONVENTIONS: tuple[Convention, ...] = (
    Convention(
        "rigify", "Rigify / Blender human metarig", {"left": "L", "right": "R"},
        {
            "root": ("spine", "torso", "root"),
            "chest": ("spine.003", "chest"),
            "neck": ("spine.004", "neck"),
            "head": ("spine.006", "head"),
            "upper_arm": ("upper_arm.{S}", "upper_arm_fk.{S}"),
            "forearm": ("forearm.{S}", "forearm_fk.{S}"),
            "hand": ("hand.{S}", "hand_fk.{S}"),
            "index": ("f_index.01.{S}",),
            "pinky": ("f_pinky.01.{S}",),
        },
    ),
    Convention(
        "mixamo", "Mixamo", {"left": "Left", "right": "Right"},
        {
            "root": ("Hips",),
            "chest": ("Spine2", "Spine1"),
            "neck": ("Neck",),
            "head": ("Head",),
            "upper_arm": ("{S}Arm",),
            "forearm": ("{S}ForeArm",),
            "hand": ("{S}Hand",),
            "index": ("{S}HandIndex1",),
            "pinky": ("{S}HandPinky1",),
        },
    ),
    Convention(
        "mpfb", "MPFB / MakeHuman (default skeleton)", {"left": "L", "right": "R"},
        {
            "root": ("root", "spine05"),
            "chest": ("spine01",),
            "neck": ("neck01",),
            "head": ("head",),
            "upper_arm": ("upperarm01.{S}",),
            "forearm": ("lowerarm01.{S}",),
            "hand": ("wrist.{S}",),
            "index": ("finger2-1.{S}",),
            "pinky": ("finger5-1.{S}",),
        },
    ),
    Convention(
        "game_engine", "MPFB game engine / Unreal mannequin", {"left": "l", "right": "r"},
        {
            "root": ("pelvis", "root"),
            "chest": ("spine_05", "spine_03", "spine_02"),
            "neck": ("neck_01",),
            "head": ("head",),
            "upper_arm": ("upperarm_{S}",),
            "forearm": ("lowerarm_{S}",),
            "hand": ("hand_{S}",),
            "index": ("index_01_{S}",),
            "pinky": ("pinky_01_{S}",),
        },
    ),
    Convention(
        "vrm", "VRM / humanoid names", {"left": "left", "right": "right"},
        {
            "root": ("hips",),
            "chest": ("upperChest", "chest", "spine"),
            "neck": ("neck",),
            "head": ("head",),
            "upper_arm": ("{S}UpperArm",),
            "forearm": ("{S}LowerArm",),
            "hand": ("{S}Hand",),
            "index": ("{S}IndexProximal",),
            "pinky": ("{S}LittleProximal",),
        },
    ),
    Convention(
        "vroid", "VRoid (J_Bip)", {"left": "L", "right": "R"},
        {
            "root": ("J_Bip_C_Hips",),
            "chest": ("J_Bip_C_UpperChest", "J_Bip_C_Chest"),
            "neck": ("J_Bip_C_Neck",),
            "head": ("J_Bip_C_Head",),
            "upper_arm": ("J_Bip_{S}_UpperArm",),
            "forearm": ("J_Bip_{S}_LowerArm",),
            "hand": ("J_Bip_{S}_Hand",),
            "index": ("J_Bip_{S}_Index1",),
            "pinky": ("J_Bip_{S}_Little1",),
        },
    ),
    Convention(
        "character_creator", "Character Creator / iClone", {"left": "L", "right": "R"},
        {
            "root": ("CC_Base_Hip", "CC_Base_BoneRoot"),
            "chest": ("CC_Base_Spine02", "CC_Base_Spine01"),
            "neck": ("CC_Base_NeckTwist01",),
            "head": ("CC_Base_Head",),
            "upper_arm": ("CC_Base_{S}_Upperarm",),
            "forearm": ("CC_Base_{S}_Forearm",),
            "hand": ("CC_Base_{S}_Hand",),
            "index": ("CC_Base_{S}_Index1",),
            "pinky": ("CC_Base_{S}_Pinky1",),
        },
    ),
)

_NAMESPACE = re.compile(r"^[^:|]*[:|]")


def normalise(name: str) -> str:
    """A bone name for matching: namespace prefix (``mixamorig:``) dropped, case folded."""
    return _NAMESPACE.sub("", name).casefold()


@dataclass
class Detection:
    convention: str
    label: str
    mapping: dict[str, str]     # role -> actual bone name in the rig
    missing: tuple[str, ...]    # required roles not found

    @property
    def complete(self) -> bool:
        return not self.missing


def match(convention: Convention, bone_names) -> dict[str, str]:
    """role -> bone name for every role of ``convention`` found among ``bone_names``."""
    by_norm: dict[str, str] = {}
    for n in bone_names:
        by_norm.setdefault(normalise(n), n)
    out: dict[str, str] = {}
    for role, candidates in convention.roles.items():
        targets = [f"{s}_{role}" for s in SIDES] if role in SIDE_ROLES else [role]
        for target in targets:
            token = convention.sides[target.split("_", 1)[0]] if role in SIDE_ROLES else ""
            for cand in candidates:
                hit = by_norm.get(cand.replace("{S}", token).casefold())
                if hit is not None and hit not in out.values():
                    out[target] = hit
                    break
    return out


def detect(bone_names) -> Detection:
    """The convention that maps most required roles (ties: the most roles overall, then table order)."""
    names = list(bone_names)
    best: Detection | None = None
    best_key = None
    for conv in CONVENTIONS:
        m = match(conv, names)
        key = (sum(r in m for r in REQUIRED), len(m))
        if best_key is None or key > best_key:
            best_key = key
            best = Detection(conv.name, conv.label, m, tuple(r for r in REQUIRED if r not in m))
    assert best is not None
    return best


def convention(name: str) -> Convention:
    for conv in CONVENTIONS:
        if conv.name == name:
            return conv
    raise KeyError(f"unknown rig naming convention {name!r}; known: {[c.name for c in CONVENTIONS]}")
