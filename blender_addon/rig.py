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
    bones = arm_obj.data.bones
    det = rig_names.detect([b.name for b in bones], {b.name: b.parent.name if b.parent else None for b in bones})
    for role, prop in ROLE_PROPS.items():
        setattr(settings, prop, det.mapping.get(role, ""))
    settings.rig_convention = det.describe()
    return det


def apply_switches(arm_obj) -> list[str]:
    """Set the custom properties the rig's convention needs before it can be driven (a generated Rigify rig:
    IK/FK switches to FK, neck and head following the chest). Returns 'bone[prop]' of each property set."""
    bones = arm_obj.data.bones
    det = rig_names.detect([b.name for b in bones], {b.name: b.parent.name if b.parent else None for b in bones})
    done = []
    for bone, props in det.switches.items():
        pb = arm_obj.pose.bones.get(bone)
        if pb is None:
            continue
        for prop, value in props.items():
            if prop in pb.keys():
                pb[prop] = value
                done.append(f"{bone}[{prop}]")
    return done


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


# ------------------------------------------------------------------------------------ the character's own pose
class PassiveState:
    """Reads the in-between bones' local transforms for :meth:`armnet.rig_pose.RigSolver.solve` (``passive``):
    every bone's ``matrix_basis``, and for bones with active constraints their evaluated ``matrix``. A read whose
    matrices equal the last read's returns the last result (no math: a tick of a rig nobody moves is cheap)."""

    def __init__(self, arm_obj, solver):
        pbs = arm_obj.pose.bones
        names = solver.geometry.names
        self.solver = solver
        self.n = len(pbs)
        self.order = None if [p.name for p in pbs] == names else np.array([pbs.find(n) for n in names])
        self.constrained = np.array([any(not c.mute and c.influence > 0 for c in pbs[n].constraints)
                                     for n in names])
        passive = [solver.geometry.index[n] for n in solver.passive_names]
        self.needs_evaluated = bool(self.constrained[passive].any()) if passive else False
        self._buf = np.empty(self.n * 16 * (2 if self.needs_evaluated else 1), dtype=np.float32)
        self._last: tuple = (b"", None)   # (the matrices read, as bytes; their result)

    def read(self, arm_obj) -> np.ndarray:
        """(1,P,4,4) for the rig's current (evaluated) state."""
        pbs = arm_obj.pose.bones
        m = self.n * 16
        buf = self._buf
        pbs.foreach_get("matrix_basis", buf[:m])
        if self.needs_evaluated:
            pbs.foreach_get("matrix", buf[m:])
        key = buf.tobytes()
        if key == self._last[0]:
            return self._last[1]
        mats = buf.reshape(-1, 4, 4).transpose(0, 2, 1).astype(float)   # column-major in memory
        basis, evaluated = mats[:self.n], (mats[self.n:] if self.needs_evaluated else None)
        if self.order is not None:
            basis = basis[self.order]
            evaluated = evaluated[self.order] if evaluated is not None else None
        out = self.solver.passive_locals(basis[None], None if evaluated is None else evaluated[None],
                                         self.constrained)
        self._last = (key, out)
        return out

    def over_frames(self, scene, arm_obj, frames: np.ndarray) -> np.ndarray:
        """(N,P,4,4) at each scene frame (fractional frames as subframes); read once when nothing animates the
        rig. The scene's current frame is restored."""
        if not _animated(arm_obj):
            return self.read(arm_obj)
        frames = np.asarray(frames, float)
        keys = np.round(frames, 3)
        uniq, inverse = np.unique(keys, return_inverse=True)
        current = (scene.frame_current, scene.frame_subframe)
        out = []
        try:
            for f in uniq:
                whole = int(np.floor(f))
                scene.frame_set(whole, subframe=float(f - whole))
                out.append(self.read(arm_obj)[0])
        finally:
            scene.frame_set(current[0], subframe=current[1])
        return np.stack(out)[inverse.reshape(-1)]


def _animated(arm_obj) -> bool:
    ad = arm_obj.animation_data
    if ad is None:
        return False
    return ad.action is not None or len(ad.drivers) > 0 or len(ad.nla_tracks) > 0


def keep_other_channels(previous, prev_slot, action, slot, skip_bones) -> int:
    """Copy ``previous``'s F-curves that animate anything but ``skip_bones`` (the in-between bones' animation,
    say) into ``action`` (``slot``), so the bake plays back what the solve saw. Returns how many were copied."""
    from . import compat

    if previous is None or previous == action:
        return 0
    skip = {f'pose.bones["{b}"]' for b in skip_bones}
    bag = compat.channelbag(action, slot)
    copied = 0
    for fc in compat.fcurves(previous, prev_slot):
        if any(fc.data_path.startswith(s) for s in skip):
            continue
        if compat.find_fcurve(action, slot, fc.data_path, fc.array_index) is not None:
            continue
        group = fc.group.name if fc.group else ""
        new = compat.new_fcurve(bag, fc.data_path, fc.array_index, group or "Object Transforms")
        n = len(fc.keyframe_points)
        new.keyframe_points.add(n)
        for prop, width, dtype in (("co", 2, np.float32), ("handle_left", 2, np.float32),
                                   ("handle_right", 2, np.float32), ("interpolation", 1, np.int32),
                                   ("handle_left_type", 1, np.int32), ("handle_right_type", 1, np.int32),
                                   ("easing", 1, np.int32)):
            buf = np.empty(n * width, dtype=dtype)
            fc.keyframe_points.foreach_get(prop, buf)
            new.keyframe_points.foreach_set(prop, buf)
        new.extrapolation = fc.extrapolation
        new.update()
        copied += 1
    return copied


def reset_inbetween(arm_obj, solver, frame: int) -> list[str]:
    """The in-between bones (not driven, between driven ones) back to rest and keyed at ``frame``: their
    animation is removed so they stay at rest. Returns their names."""
    from . import compat

    ad = arm_obj.animation_data
    names = [n for n in solver.passive_names if n != solver.mapping["root"]]
    if ad is not None and ad.action is not None:
        slot = ad.action_slot if compat.LAYERED_ACTIONS else None
        paths = {f'pose.bones["{n}"].{p}' for n in names
                 for p in ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale")}
        compat.remove_fcurves(ad.action, slot, paths)
    from mathutils import Matrix

    for n in names:
        pb = arm_obj.pose.bones[n]
        pb.matrix_basis = Matrix.Identity(4)
        pb.keyframe_insert("location", frame=frame)
        rot = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(pb.rotation_mode,
                                                                                            "rotation_euler")
        pb.keyframe_insert(rot, frame=frame)
    return names


def save_bone_map(settings, path: str):
    """The panel's mapping as a preset file (:func:`armnet.rig_names.bone_map_to_dict`)."""
    import json
    from pathlib import Path

    name = settings.armature.name if settings.armature is not None else Path(path).stem
    out = Path(path)
    if out.suffix.lower() != ".json":
        out = out.with_suffix(".json")
    out.write_text(json.dumps(rig_names.bone_map_to_dict(mapping_from_settings(settings), name), indent=1))
    return out


def load_bone_map(settings, path: str) -> list[str]:
    """A preset into the panel (every role; absent roles cleared). Returns the bones not in the current rig."""
    from .session import SessionError

    try:
        bones = rig_names.read_bone_map(path)
    except ValueError as exc:
        raise SessionError(str(exc)) from None
    for role, prop in ROLE_PROPS.items():
        setattr(settings, prop, bones.get(role, ""))
    settings.rig_convention = f"preset {path.rsplit('/', 1)[-1]}"
    arm = settings.armature
    have = set(arm.data.bones.keys()) if arm is not None and arm.type == 'ARMATURE' else set()
    return [b for b in bones.values() if b not in have]
