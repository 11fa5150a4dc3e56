"""Take -> action: the take's complete frames on the device clock solved as in the live session
(:mod:`armnet.spine`), resampled onto the scene's frames (one key per scene frame over the take's span; optionally
raw keys at the device sample times instead), written as quaternion keys grouped by bone, in bulk
(``keyframe_points.add`` + ``foreach_set``). Blender's side only: settings in, keys out."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from armnet.body import Calibration
from armnet.rig_pose import continuous_quaternions
from armnet.spine import resample_take_pose, scene_key_times, solve_take_pose

from . import compat
from .session import SessionError


def solve_take(path, solver, predictor, calibration: Calibration | None = None, passive=None) -> dict:
    """All complete frames of a take through the live path, on the device clock: device times (N,), rig pose
    (N frames), the take, and which calibration was used (``calibration``: the scene's, for takes without one;
    the take's own wins). ``passive``: a function of the device times giving the rig's in-between bones per
    frame (:meth:`blender_addon.rig.PassiveState.over_frames`), None for rest."""
    from armnet.takes import TakeError, open_take

    try:
        take = open_take(path, on_corrupt="skip")
    except (TakeError, OSError) as exc:
        raise SessionError(f"take {Path(path).name}: {exc}") from None
    source = "take"
    if take.header.get("calibration"):
        calibration = Calibration.from_dict(take.header["calibration"])
    elif calibration is None:
        raise SessionError(f"take {take.name} has no calibration and none was given")
    else:
        source = "scene"
    try:
        frames = take.frames([s for s in calibration.stations])
    except TakeError as exc:
        raise SessionError(f"take {take.name}: {exc}") from None
    if not len(frames):
        raise SessionError(f"take {take.name} has no complete frame")
    predictor.reset()
    try:
        pose = solve_take_pose(solver, frames, calibration, predictor, anchor=take.stage_anchor(),
                               passive=None if passive is None else passive(frames.device_s))
    except ValueError as exc:
        raise SessionError(f"take {take.name}: {exc}") from None
    return {"t": frames.device_s, "pose": pose, "take": take, "frames": frames, "solve": pose.first,
            "calibration": calibration, "calibration_source": source}


def _interp_linear() -> int:
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


def write_action(context, arm_obj, bones: list[str], quats: np.ndarray, root: str, root_loc: np.ndarray,
                 frames: np.ndarray, name: str, continuous: bool = False):
    """An action on ``arm_obj`` with quaternion keys (N frames) for ``bones`` and location keys for ``root``
    (``continuous``: the quaternions already keep one hemisphere from key to key)."""
    wm = context.window_manager
    if not continuous:
        quats = continuous_quaternions(quats, axis=0)
    action = bpy.data.actions.new(name)
    if not compat.LAYERED_ACTIONS:  # slots carry the ID type from 4.4; Action.id_root is gone in 5.0
        action.id_root = 'OBJECT'
    slot = compat.assign_action(arm_obj, action)
    bag = compat.channelbag(action, slot)
    n = len(frames)
    lin = _interp_linear()
    interp = np.full(n, lin, dtype=np.int32)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = frames
    channels = [(b, "rotation_quaternion", quats[:, j, i], i) for j, b in enumerate(bones) for i in range(4)]
    channels += [(root, "location", root_loc[:, i], i) for i in range(3)]
    wm.progress_begin(0, len(channels))
    try:
        for step, (bone, prop, values, index) in enumerate(channels):
            pb = arm_obj.pose.bones[bone]
            if prop == "rotation_quaternion":
                pb.rotation_mode = 'QUATERNION'
            fc = compat.new_fcurve(bag, f'pose.bones["{bone}"].{prop}', index, bone)
            fc.keyframe_points.add(n)
            co[:, 1] = values
            fc.keyframe_points.foreach_set("co", co.ravel())
            fc.keyframe_points.foreach_set("interpolation", interp)
            fc.update()
            wm.progress_update(step + 1)
    finally:
        wm.progress_end()
    return action


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def bake(context, take_path: str, solver, predictor, arm_obj, action_name: str = "", *,
         sample_keys: bool = False, calibration: Calibration | None = None) -> dict:
    """Bake a take onto ``arm_obj``: one key per scene frame from ``scene.frame_start`` over the take's span
    (the pose at that frame's device time, from the device samples), or with ``sample_keys`` one key per device
    frame at its (fractional) scene frame. ``calibration``: used when the take has none. The result's
    ``report`` says what was keyed."""
    from . import rig

    scene = context.scene
    fps = scene_fps(scene)
    rig.apply_switches(arm_obj)   # e.g. a generated Rigify rig's IK/FK switches to FK, as live
    state = rig.PassiveState(arm_obj, solver)   # the in-between bones as animated at each sample's scene frame
    out = solve_take(take_path, solver, predictor, calibration,
                     passive=lambda t: state.over_frames(scene, arm_obj, scene.frame_start + (t - t[0]) * fps))
    pose, t = out["pose"], out["t"]
    take_name, take_path = out["take"].name, out["take"].path
    source, index = out["calibration_source"], out["frames"].index
    del out  # the take's rows and frames are not needed for the keys: bounded memory for long takes
    if sample_keys:
        frames = scene.frame_start + (t - t[0]) * fps
        quats, root = pose.quats, pose.root
        what = f"{len(frames)} keys at the device's samples"
    else:
        frames, times = scene_key_times(t, fps, scene.frame_start)
        quats, root = resample_take_pose(pose, times)
        what = f"{len(frames)} keys on scene frames {int(frames[0])}-{int(frames[-1])}"
    name = action_name or take_name
    ad = arm_obj.animation_data
    previous = (ad.action, ad.action_slot if compat.LAYERED_ACTIONS else None) if ad and ad.action else (None, None)
    action = write_action(context, arm_obj, pose.bones, quats, solver.mapping["root"], root, frames, name,
                          continuous=True)
    rig.keep_other_channels(*previous, action, arm_obj.animation_data.action_slot if compat.LAYERED_ACTIONS
                            else None, pose.bones)   # the in-between bones' animation plays back as solved
    scene.frame_end = max(scene.frame_end, int(np.ceil(frames[-1])))
    span = float(t[-1] - t[0])
    gaps = int(np.sum(np.diff(index) > np.median(np.diff(index)))) if len(t) > 2 else 0
    report = (f"Baked {what} into {action.name} from {len(t)} device frames ({span:.2f} s on the device clock"
              f"{f', {gaps} gap(s) bridged' if gaps else ''})")
    if source == "scene":
        report += "; the take has no calibration: used the scene's"
    return {"action": action, "frames": frames, "pose": pose, "t": t, "take_path": take_path, "report": report,
            "calibration_source": source}
