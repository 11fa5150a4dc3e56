"""A matrix of character rigs built from bone names and rest poses (no third-party assets): every naming
convention ArmNet knows, with its own in-between bones (spine segments, clavicles, neck, twist bones), in a
T-pose, an A-pose or arms down, Z up facing -Y (Blender) at any scale. Pure data + numpy: the core tests build
:class:`armnet.rig_pose.RigGeometry` from it, the Blender tests edit bones."""

from __future__ import annotations

import numpy as np

# name -> (expected convention, centre chain root..chest..head with the roles' positions, side chain builder)
# centre: list of (name, role or None, height along the spine 0 = hips .. 1 = top of the head)
# side: list of (name with {S}, role or None, where: 'clav' | 'upper' | 'upper_mid' | 'fore' | 'fore_mid' |
#                'hand' | 'index' | 'pinky' | 'twist_upper' | 'twist_fore') -- twist_* hang beside the chain
RIGS = {
    "metarig": ("rigify", {"left": "L", "right": "R"},
                [("spine", "root"), ("spine.001", None), ("spine.002", None), ("spine.003", "chest"),
                 ("spine.004", "neck"), ("spine.005", None), ("spine.006", "head")],
                [("shoulder.{S}", "clav"), ("upper_arm.{S}", "upper"), ("forearm.{S}", "fore"),
                 ("hand.{S}", "hand"), ("f_index.01.{S}", "index"), ("f_pinky.01.{S}", "pinky")]),
    "mixamo": ("mixamo", {"left": "Left", "right": "Right"},
               [("mixamorig:Hips", "root"), ("mixamorig:Spine", None), ("mixamorig:Spine1", None),
                ("mixamorig:Spine2", "chest"), ("mixamorig:Neck", "neck"), ("mixamorig:Head", "head")],
               [("mixamorig:{S}Shoulder", "clav"), ("mixamorig:{S}Arm", "upper"),
                ("mixamorig:{S}ForeArm", "fore"), ("mixamorig:{S}Hand", "hand"),
                ("mixamorig:{S}HandIndex1", "index"), ("mixamorig:{S}HandPinky1", "pinky")]),
    "mixamo_other_prefix": ("mixamo", {"left": "Left", "right": "Right"},
                            [("Character1_Hips", "root"), ("Character1_Spine", None),
                             ("Character1_Spine1", None), ("Character1_Spine2", "chest"),
                             ("Character1_Neck", "neck"), ("Character1_Head", "head")],
                            [("Character1_{S}Shoulder", "clav"), ("Character1_{S}Arm", "upper"),
                             ("Character1_{S}ForeArm", "fore"), ("Character1_{S}Hand", "hand")]),
    "humanik": ("mixamo", {"left": "Left", "right": "Right"},
                [("Hips", "root"), ("Spine", None), ("Spine1", None), ("Spine2", "chest"), ("Neck", "neck"),
                 ("Head", "head")],
                [("{S}Shoulder", "clav"), ("{S}Arm", "upper"), ("{S}ForeArm", "fore"), ("{S}Hand", "hand")]),
    "daz_genesis": ("daz", {"left": "l", "right": "r"},
                    [("hip", "root"), ("abdomenLower", None), ("abdomenUpper", None), ("chestLower", None),
                     ("chestUpper", "chest"), ("neckLower", "neck"), ("neckUpper", None), ("head", "head")],
                    [("{S}Collar", "clav"), ("{S}ShldrBend", "upper"), ("{S}ShldrTwist", "upper_mid"),
                     ("{S}ForearmBend", "fore"), ("{S}ForearmTwist", "fore_mid"), ("{S}Hand", "hand"),
                     ("{S}Index1", "index"), ("{S}Pinky1", "pinky")]),
    "character_creator": ("character_creator", {"left": "L", "right": "R"},
                          [("CC_Base_Hip", "root"), ("CC_Base_Waist", None), ("CC_Base_Spine01", None),
                           ("CC_Base_Spine02", "chest"), ("CC_Base_NeckTwist01", "neck"),
                           ("CC_Base_NeckTwist02", None), ("CC_Base_Head", "head")],
                          [("CC_Base_{S}_Clavicle", "clav"), ("CC_Base_{S}_Upperarm", "upper"),
                           ("CC_Base_{S}_UpperarmTwist01", "twist_upper"), ("CC_Base_{S}_Forearm", "fore"),
                           ("CC_Base_{S}_ForearmTwist01", "twist_fore"), ("CC_Base_{S}_Hand", "hand"),
                           ("CC_Base_{S}_Index1", "index"), ("CC_Base_{S}_Pinky1", "pinky")]),
    "vroid": ("vroid", {"left": "L", "right": "R"},
              [("J_Bip_C_Hips", "root"), ("J_Bip_C_Spine", None), ("J_Bip_C_Chest", None),
               ("J_Bip_C_UpperChest", "chest"), ("J_Bip_C_Neck", "neck"), ("J_Bip_C_Head", "head")],
              [("J_Bip_{S}_Shoulder", "clav"), ("J_Bip_{S}_UpperArm", "upper"), ("J_Bip_{S}_LowerArm", "fore"),
               ("J_Bip_{S}_Hand", "hand"), ("J_Bip_{S}_Index1", "index"), ("J_Bip_{S}_Little1", "pinky")]),
    "vrm": ("vrm", {"left": "left", "right": "right"},
            [("hips", "root"), ("spine", None), ("chest", None), ("upperChest", "chest"), ("neck", "neck"),
             ("head", "head")],
            [("{S}Shoulder", "clav"), ("{S}UpperArm", "upper"), ("{S}LowerArm", "fore"), ("{S}Hand", "hand"),
             ("{S}IndexProximal", "index"), ("{S}LittleProximal", "pinky")]),
    "unreal": ("unreal", {"left": "l", "right": "r"},
               [("pelvis", "root"), ("spine_01", None), ("spine_02", None), ("spine_03", "chest"),
                ("neck_01", "neck"), ("head", "head")],
               [("clavicle_{S}", "clav"), ("upperarm_{S}", "upper"), ("lowerarm_{S}", "fore"),
                ("hand_{S}", "hand"), ("index_01_{S}", "index"), ("pinky_01_{S}", "pinky")]),
    "cmu_asf": ("cmu_asf", {"left": "l", "right": "r"},
                [("hip", "root"), ("lowerback", None), ("upperback", None), ("thorax", "chest"),
                 ("lowerneck", "neck"), ("upperneck", None), ("head", "head")],
                [("{S}clavicle", "clav"), ("{S}humerus", "upper"), ("{S}radius", "fore"), ("{S}wrist", "hand")]),
    "bandai": ("bandai", {"left": "L", "right": "R"},
               [("Hips", "root"), ("Spine", None), ("Chest", "chest"), ("Neck", "neck"), ("Head", "head")],
               [("Shoulder_{S}", "clav"), ("UpperArm_{S}", "upper"), ("LowerArm_{S}", "fore"),
                ("Hand_{S}", "hand")]),
}

POSES = {"T": 0.0, "A": 45.0, "down": 80.0}   # arm angle below horizontal, degrees


def build(rig: str, user, pose: str = "T", scale: float = 1.0, seed: int = 0):
    """Bones of ``rig`` as [(name, parent, head, tail, roll)], armature space (Z up, facing -Y), and the expected
    role -> bone mapping. Proportions are the user's (``armnet.body.Measurements``) times ``scale``."""
    _, sides, centre, side_chain = RIGS[rig]
    rng = np.random.default_rng(seed)
    ls, ua, fa = user.shoulder_half_width_m, user.upper_arm_m, user.forearm_m
    y0 = 1.45
    bones, roles = [], {}
    # centre chain: hips 1.0 -> chest 1.3 -> shoulders at 1.45 -> neck -> head top 1.8
    i_chest = [r for _, r in centre].index("chest")
    i_head = len(centre) - 1
    zs = list(np.linspace(1.0, 1.3, i_chest + 1)) + list(np.linspace(1.47, 1.62, i_head - i_chest))
    zs.append(1.82)
    for k, (name, role) in enumerate(centre):
        tail_z = y0 if k == i_chest else zs[k + 1]
        bones.append([name, centre[k - 1][0] if k else None, (0, 0.01 * k, zs[k]), (0, 0.01 * k, tail_z)])
        if role:
            roles[role] = name
    chest = centre[i_chest][0]
    a = np.radians(POSES[pose])
    for side, sx in (("left", 1.0), ("right", -1.0)):
        tok = sides[side]
        d = np.array([sx * np.cos(a), 0.0, -np.sin(a)])       # along the arm
        fwd = np.array([0.0, -1.0, 0.0])
        sh = np.array([sx * ls, 0.0, y0])
        el, wr = sh + ua * d, sh + (ua + fa) * d
        where = {"clav": (np.array([sx * 0.03, 0, y0]), sh), "upper": (sh, el), "upper_mid": (sh + 0.5 * ua * d, el),
                 "fore": (el, wr), "fore_mid": (el + 0.5 * fa * d, wr), "hand": (wr, wr + 0.09 * d),
                 "index": (wr + 0.09 * d + 0.03 * fwd, wr + 0.13 * d + 0.03 * fwd),
                 "pinky": (wr + 0.08 * d - 0.03 * fwd, wr + 0.11 * d - 0.03 * fwd),
                 "twist_upper": (sh + 0.5 * ua * d, el), "twist_fore": (el + 0.5 * fa * d, wr)}
        if "upper_mid" in [w for _, w in side_chain]:
            where["upper"] = (sh, sh + 0.5 * ua * d)
            where["fore"] = (el, el + 0.5 * fa * d)
        prev = chest
        last = {}
        for name, w in side_chain:
            n = name.replace("{S}", tok)
            parent = {"index": last.get("hand"), "pinky": last.get("hand"), "twist_upper": last.get("upper"),
                      "twist_fore": last.get("fore")}.get(w, prev)
            h, t = where[w]
            bones.append([n, parent, tuple(h), tuple(t)])
            last[w] = n
            if w not in ("index", "pinky", "twist_upper", "twist_fore"):
                prev = n
            role = {"upper": "upper_arm", "fore": "forearm", "hand": "hand", "index": "index",
                    "pinky": "pinky"}.get(w)
            if role:
                roles[f"{side}_{role}"] = n
    out = [(n, p, np.asarray(h, float) * scale, np.asarray(t, float) * scale, float(rng.uniform(-2, 2)))
           for n, p, h, t in bones]
    return out, roles


def geometry(bones):
    from armnet.rig_pose import RigGeometry

    names = [b[0] for b in bones]
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    return RigGeometry.from_heads_tails(names, parents, [b[2] for b in bones], [b[3] for b in bones],
                                        [b[4] for b in bones])
