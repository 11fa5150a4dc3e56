"""Reading a Blender armature into armnet's rig geometry, and writing solved poses back onto pose bones."""

from __future__ import annotations

import numpy as np

from armnet import rig_names
from armnet.rig_pose import RigError, RigGeometry

#: role -> property name on the scene settings (armnet.bone_<role>)
ROLE_PROPS = {role: f"bone_{role}" for role in rig_names.ROLES}


def geometry(arm_obj) -> RigGeometry:
    bones = arm_obj.data.bones
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    parents = [index[b.parent.name] if b.parent else -1 for b in bones]
    n = len(bones)
    rest = np.empty(n * 16, dtype=np.float32)
    bones.foreach_get("matrix_local", rest)
    # foreach_get flattens matrices column-major (Blender's memory order); transpose back to rows.
    rest = rest.reshape(n, 4, 4).transpose(0, 2, 1).astype(float)
    lengths = np.empty(n, dtype=np.float32)
    bones.foreach_get("length", lengths)
    return RigGeometry(names, parents, rest, lengths.astype(float))


def mapping_from_settings(settings) -> dict[str, str]:
    return {role: getattr(settings, prop) for role, prop in ROLE_PROPS.items() if getattr(settings, prop)}


def detect_into_settings(arm_obj, settings) -> rig_names.Detection:
    det = rig_names.detect([b.name for b in arm_obj.data.bones])
    for role, prop in ROLE_PROPS.items():
        setattr(settings, prop, det.mapping.get(role, ""))
    settings.rig_convention = det.label
    return det


def check_armature(settings):
    """The target armature object, or RigError naming what is wrong."""
    obj = settings.armature
    if obj is None:
        raise RigError("no target armature: pick one in the Rig panel")
    if obj.type != 'ARMATURE':
        raise RigError(f"{obj.name} is not an armature")
    return obj


class PoseWriter:
    """Writes a :class:`armnet.rig_pose.RigPose` frame onto the pose bones (quaternion mode)."""

    def __init__(self, arm_obj, bone_names: list[str], root_name: str):
        pose = arm_obj.pose
        missing = [b for b in bone_names if b not in pose.bones]
        if missing:
            raise RigError(f"rig bones missing: {', '.join(missing)}")
        self.pbones = [pose.bones[b] for b in bone_names]
        for pb in self.pbones:
            if pb.rotation_mode != 'QUATERNION':
                pb.rotation_mode = 'QUATERNION'
        self.root = pose.bones[root_name]
        self.names = list(bone_names)

    def write(self, quats: np.ndarray, root_location: np.ndarray) -> None:
        """One frame: ``quats`` (D,4) in the order of ``bone_names``, ``root_location`` (3,)."""
        for pb, q in zip(self.pbones, quats.tolist()):
            pb.rotation_quaternion = q
        self.root.location = root_location.tolist()
