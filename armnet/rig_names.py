"""Bone-name tables for mapping a character rig onto ArmNet's body roles (plain data plus a matcher; no bpy).

Roles (what the live solve drives or reads):

- ``root``: the top of the hierarchy that takes the torso sensor's translation (hips/pelvis).
- ``chest``: the spine bone the shoulders hang from; takes the torso sensor's rotation.
- ``head``: takes the head sensor's rotation. ``neck`` is only read (it keeps the character's own pose).
- per side (``left_``/``right_``): ``upper_arm``, ``forearm``, ``hand`` (driven) and ``index``/``pinky`` (the first
  joints of those fingers, read only to find which way the palm faces in the rest pose).

A convention lists candidate names per role; ``{S}`` stands for the side token of that convention (e.g. ``L``/
``R``, ``Left``/``Right``), ``{s}`` for its first letter (MotionBuilder's ``LThumb``). This is the one naming
table: the add-on's rig detection and the BVH importer (:mod:`armnet.skeletons`, which adds only what is not a
name: file units, leading frames to skip, a palm axis for hands without fingers) both use it. Matching is case-insensitive; a prefix or suffix common to the rig's names
(``mixamorig:``, ``Character1_``, ``_01``) is found and ignored, and the hierarchy decides what names alone cannot:
the chest is the bone the shoulders and the head hang from, the neck the first bone from there to the head.
:func:`detect` returns the best mapping with the convention, the affix and the missing roles; the add-on shows it
in the Rig panel where each role can be edited by hand (and saved as a preset).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

SIDES = ("left", "right")
SIDE_ROLES = ("upper_arm", "forearm", "hand", "index", "pinky")
#: Roles only the BVH importer reads (armnet.skeletons): the bone carrying the wrist's flexion when it is not the
#: wrist joint, a finger along the hand's long axis, the thumb.
BVH_SIDE_ROLES = ("hand_bone", "finger", "thumb")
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
    #: custom properties to set before driving, bone (with {S}) -> {property: value} (Rigify's IK/FK switch)
    switches: dict[str, dict[str, float]] = field(default_factory=dict)


CONVENTIONS: tuple[Convention, ...] = (
    Convention(
        "rigify", "Rigify / Blender human metarig", {"left": "L", "right": "R"},
        {
            "root": ("spine", "root"),
            "chest": ("spine.003",),
            "neck": ("spine.004",),
            "head": ("spine.006",),
            "upper_arm": ("upper_arm.{S}",),
            "forearm": ("forearm.{S}",),
            "hand": ("hand.{S}",),
            "index": ("f_index.01.{S}",),
            "pinky": ("f_pinky.01.{S}",),
        },
    ),
    # A generated Rigify rig: its FK controls (the ORG/DEF bones follow them through constraints once the IK/FK
    # switch is at 1.0 = FK); the torso control carries the translation, the upper FK spine control the chest;
    # the neck and head follow the chest (neck_follow, head_follow = 1).
    Convention(
        "rigify_generated", "Rigify (generated rig, FK controls)", {"left": "L", "right": "R"},
        {
            "root": ("torso",),
            "chest": ("spine_fk.003", "spine_fk.002", "chest"),
            "neck": ("neck",),
            "head": ("head",),
            "upper_arm": ("upper_arm_fk.{S}",),
            "forearm": ("forearm_fk.{S}",),
            "hand": ("hand_fk.{S}",),
            "index": ("ORG-f_index.01.{S}", "f_index.01.{S}"),
            "pinky": ("ORG-f_pinky.01.{S}", "f_pinky.01.{S}"),
        },
        {"upper_arm_parent.{S}": {"IK_FK": 1.0}, "torso": {"neck_follow": 1.0, "head_follow": 1.0}},
    ),
    # Mixamo with any namespace prefix, and the unprefixed MotionBuilder / HumanIK names (Spine2 = upper chest;
    # the CMU MotionBuilder conversion's Spine1 is found as the bone the shoulders hang from; there LeftHand only
    # twists and LeftFingerBase carries the wrist's flexion)
    Convention(
        "mixamo", "Mixamo / MotionBuilder HumanIK", {"left": "Left", "right": "Right"},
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
            "finger": ("{S}HandMiddle1", "{S}HandIndex1"),
            "hand_bone": ("{S}FingerBase",),
            "thumb": ("{s}Thumb",),
        },
    ),
    Convention(
        "daz", "Daz / Poser / Genesis", {"left": "l", "right": "r"},
        {
            "root": ("hip", "hips", "pelvis"),
            "chest": ("chestUpper", "chest"),
            "neck": ("neckLower", "neck"),
            "head": ("head",),
            "upper_arm": ("{S}ShldrBend", "{S}Shldr"),
            "forearm": ("{S}ForearmBend", "{S}ForeArm"),
            "hand": ("{S}Hand",),
            "index": ("{S}Index1",),
            "pinky": ("{S}Pinky1",),
            "finger": ("{S}Mid1",),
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
            "finger": ("CC_Base_{S}_Mid1",),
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
        "unreal", "Unreal mannequin / MPFB game engine", {"left": "l", "right": "r"},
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
        "bandai", "Bandai Namco Research Motion", {"left": "L", "right": "R"},
        {
            "root": ("Hips",),
            "chest": ("Chest",),
            "neck": ("Neck",),
            "head": ("Head",),
            "upper_arm": ("UpperArm_{S}",),
            "forearm": ("LowerArm_{S}",),
            "hand": ("Hand_{S}",),
        },
    ),
    Convention(
        "cmu_asf", "CMU (ASF/AMC skeleton)", {"left": "l", "right": "r"},
        {
            "root": ("hip", "root"),
            "chest": ("thorax",),
            "neck": ("lowerneck",),
            "head": ("head",),
            "upper_arm": ("{S}humerus",),
            "forearm": ("{S}radius",),
            "hand": ("{S}wrist",),
            "hand_bone": ("{S}hand",),
            "finger": ("{S}fingers",),
            "thumb": ("{S}thumb",),
        },
    ),
)

#: Prefixes that mark a generated Rigify rig's internal bones (driven by constraints: never mapped by affix).
INTERNAL_PREFIXES = ("org-", "def-", "mch-")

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
    affix: tuple[str, str] = ("", "")    # the prefix and suffix around the table's names (e.g. "mixamorig:")
    switches: dict[str, dict[str, float]] = field(default_factory=dict)   # bone -> {property: value} to set

    @property
    def complete(self) -> bool:
        return not self.missing

    def describe(self) -> str:
        """One line for the panel and the CLI: the convention, the affix and the missing roles."""
        affix = " + ".join(repr(a) for a in self.affix if a)
        text = self.label + (f" (names with {affix})" if affix else "")
        return text + (f"; missing: {', '.join(self.missing)}" if self.missing else "")


def _targets(convention: Convention):
    """(role, candidate name casefolded) pairs of ``convention``, sides substituted."""
    for role, candidates in convention.roles.items():
        if role in SIDE_ROLES or role in BVH_SIDE_ROLES:
            for side in SIDES:
                tok = convention.sides[side]
                for cand in candidates:
                    yield f"{side}_{role}", cand.replace("{S}", tok).replace("{s}", tok[0]).casefold()
        else:
            for cand in candidates:
                yield role, cand.casefold()


def match(convention: Convention, bone_names, affix: tuple[str, str] = ("", "")) -> dict[str, str]:
    """role -> bone name for every role of ``convention`` found among ``bone_names`` as ``prefix + name +
    suffix`` (case-insensitive; with no affix a namespace such as ``mixamorig:`` is ignored too). A bone plays
    one role, except that the BVH importer's roles may reuse one (a finger base is both ``index`` and
    ``finger``)."""
    pre, suf = affix
    by_norm: dict[str, str] = {}
    for n in bone_names:
        by_norm.setdefault(n.casefold(), n)
        if not pre and not suf:
            by_norm.setdefault(normalise(n), n)
    out: dict[str, str] = {}
    for target, cand in _targets(convention):
        if target in out:
            continue
        hit = by_norm.get(pre + cand + suf)
        if hit is not None and (target.partition("_")[2] in BVH_SIDE_ROLES or hit not in out.values()):
            out[target] = hit
    return out


def _affixes(convention: Convention, folded: list[str]) -> list[tuple[str, str]]:
    """Prefix/suffix pairs under which the convention's names occur, most roles first (at most four)."""
    count: dict[tuple[str, str], set] = {}
    cands = list(_targets(convention))
    for n in folded:
        for target, cand in cands:
            i = n.find(cand)
            if i < 0:
                continue
            pre, suf = n[:i], n[i + len(cand):]
            if (pre or suf) and not pre.startswith(INTERNAL_PREFIXES):
                count.setdefault((pre, suf), set()).add(target)
    ranked = sorted(count, key=lambda a: -len(count[a]))
    return [a for a in ranked if len(count[a]) >= 4][:4]


def _ancestors(parents: dict[str, str | None], name: str) -> list[str]:
    out, p, seen = [], parents.get(name), {name}
    while p is not None and p not in seen:
        out.append(p)
        seen.add(p)
        p = parents.get(p)
    return out


def _structure(mapping: dict[str, str], parents: dict[str, str | None] | None) -> tuple[dict[str, str], bool]:
    """``mapping`` checked against the hierarchy (arm chains; the chest above both arms and the head; the root
    above the chest) and completed from it: the chest is the bone the shoulders and the head hang from (their
    nearest common ancestor) when the named one is not, the neck the first bone from the chest to the head."""
    if parents is None:
        return mapping, True
    m = dict(mapping)
    ok = True
    for s in SIDES:
        ua, fa, h = (m.get(f"{s}_{r}") for r in ("upper_arm", "forearm", "hand"))
        if ua and fa and h and not (ua in _ancestors(parents, fa) and fa in _ancestors(parents, h)):
            ok = False
    ends = [m.get("left_upper_arm"), m.get("right_upper_arm"), m.get("head")]
    if all(ends):
        chains = [_ancestors(parents, e) for e in ends]
        common = [b for b in chains[0] if all(b in c for c in chains[1:])]
        chest = m.get("chest")
        if common and (chest is None or any(chest not in c for c in chains)):
            m["chest"] = common[0]
        chest = m.get("chest")
        if chest:
            up = _ancestors(parents, m["head"])
            below = up[:up.index(chest)] if chest in up else []
            neck = m.get("neck")
            if below and (neck is None or neck not in below):
                m["neck"] = below[-1]
            root = m.get("root")
            above = _ancestors(parents, chest)
            if root is None or (root != chest and root not in above):
                if above:
                    m["root"] = above[-1]
                else:
                    ok = False
    return m, ok


def detect(bone_names, parents=None, only: str | None = None) -> Detection:
    """The convention that maps most required roles (then: the hierarchy agrees, no affix, most roles, table
    order). ``parents``: bone -> parent name (or None) for the structure checks (see :func:`_structure`); names
    may carry any prefix or suffix (``mixamorig1:``, ``Armature_``, ``_01``): every convention is also tried
    with the affixes under which its names occur. ``only``: that convention's name (:func:`convention`)."""
    names = list(bone_names)
    parent_of = dict(parents) if parents is not None else None
    folded = [n.casefold() for n in names]
    best: Detection | None = None
    best_key = None
    for order, conv in enumerate(CONVENTIONS if only is None else (convention(only),)):
        for affix in [("", "")] + _affixes(conv, folded):
            named = match(conv, names, affix)
            m, ok = _structure(named, parent_of)
            key = (sum(r in m for r in REQUIRED), ok, affix == ("", ""), len(named), len(m), -order)
            if best_key is None or key > best_key:
                best_key = key
                switches = {}
                for bone, props in conv.switches.items():
                    for side in (SIDES if "{S}" in bone else ("",)):
                        b = bone.replace("{S}", conv.sides[side]) if side else bone
                        actual = next((n for n in names if n.casefold() == affix[0] + b.casefold() + affix[1]), None)
                        if actual is not None:
                            switches[actual] = dict(props)
                best = Detection(conv.name, conv.label, m, tuple(r for r in REQUIRED if r not in m), affix,
                                 switches)
    assert best is not None
    return best


def convention(name: str) -> Convention:
    for conv in CONVENTIONS:
        if conv.name == name:
            return conv
    raise KeyError(f"unknown rig naming convention {name!r}; known: {[c.name for c in CONVENTIONS]}")


# ------------------------------------------------------------------------------------------- bone-map presets
#: add-on role -> BVH joint role (armnet.skeletons.RigMap): a bone's head is its joint
BVH_JOINT_ROLES = {"chest": "chest", "neck": "neck", "head": "head"}
for _s in SIDES:
    BVH_JOINT_ROLES.update({f"{_s}_upper_arm": f"{_s}_shoulder", f"{_s}_forearm": f"{_s}_elbow",
                            f"{_s}_hand": f"{_s}_wrist", f"{_s}_index": f"{_s}_index", f"{_s}_pinky": f"{_s}_pinky"})


def bone_map_to_dict(mapping: dict[str, str], name: str = "custom") -> dict:
    """A bone-map preset (JSON-ready): ``bones`` (role -> bone, the add-on's roles) and the same as ``joints``
    (armnet.skeletons.RigMap's roles), so one file serves the Rig panel and ``armnet predict --rig FILE``;
    ``unit_m`` null: from the skeleton."""
    bones = {r: b for r, b in mapping.items() if b and r in ROLES}
    joints = {BVH_JOINT_ROLES[r]: b for r, b in bones.items() if r in BVH_JOINT_ROLES}
    return {"name": name, "bones": bones, "joints": joints, "unit_m": None, "skip_frames": 0}


def bone_map_from_dict(d, where: str = "bone map") -> dict[str, str]:
    """role -> bone from a preset (:func:`bone_map_to_dict`); ValueError starting with ``where`` otherwise."""
    bones = d.get("bones") if isinstance(d, dict) else None
    if not isinstance(bones, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in bones.items()):
        raise ValueError(f"{where}: needs 'bones', an object of role -> bone name (strings)")
    unknown = sorted(set(bones) - set(ROLES))
    if unknown:
        raise ValueError(f"{where}: unknown roles {unknown}; known: {list(ROLES)}")
    return dict(bones)


def read_bone_map(path) -> dict[str, str]:
    """A bone-map preset file -> role -> bone; ValueError naming the file for anything that is not one."""
    import json

    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: bone map is not UTF-8 text ({exc.reason})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{exc.lineno}: bone map is not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise ValueError(f"{path}: bone map is nested too deeply") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the bone map ({exc.strerror})") from None
    return bone_map_from_dict(data, str(path))
