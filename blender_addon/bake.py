"""Take -> action: every complete frame of a take solved as in the live session (one vectorised call), written
as quaternion keys grouped by bone, in bulk (``keyframe_points.add`` + ``foreach_set``), at the take's own
timing mapped onto the scene's frame rate."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from armnet.body import Calibration
from armnet.poses import Poses
from armnet.rig_pose import continuous_quaternions, solve_body

from . import compat
from .session import SessionError

DEVICE_UNITS = {"in": "inches", "cm": "cm"}


def frames_from_records(records, stations) -> tuple[np.ndarray, list[dict]]:
    """Group records into complete frames exactly as the live reader does (:mod:`armnet.fastrak.frames`); a
    frame's time is its last record's arrival."""
    from armnet.fastrak.frames import complete_frames

    frames = complete_frames(records, stations)
    return np.asarray([f[max(f)].arrival_s for f in frames], float), frames


def anchor_from_header(header: dict) -> Poses | None:
    a = (header.get("extra") or {}).get("stage_anchor")
    if not a:
        return None
    return Poses(np.asarray(a["pos"], float).reshape(1, 3), np.asarray(a["rot"], float).reshape(1, 3, 3))


def solve_take(path, solver, predictor, calibration: Calibration | None = None, passive=None) -> dict:
    """All frames of a take through the live path (:func:`armnet.rig_pose.solve_body`, one call for N frames):
    times (N,), rig pose (N frames). ``passive``: a function of the frame times giving the in-between bones'
    local transforms (:meth:`blender_addon.rig.PassiveState.over_frames`), or None for rest."""
    from armnet.fastrak.sensor_poses import records_to_poses
    from armnet.takes import TakeError, open_take

    try:
        take = open_take(path, on_corrupt="skip")
    except (TakeError, OSError) as exc:
        raise SessionError(f"take {Path(path).name}: {exc}") from None
    if calibration is None:
        if not take.header.get("calibration"):
            raise SessionError(f"take {take.name} has no calibration")
        calibration = Calibration.from_dict(take.header["calibration"])
    units = DEVICE_UNITS.get(take.units, take.units)
    stations = [s for s in take.stations if s in calibration.stations]
    records = [r for r in take.to_records() if r.station in stations]
    t, frames = frames_from_records(records, stations)
    if not frames:
        raise SessionError(f"take {take.name} has no complete frame")
    flat = [r for f in frames for r in (f[s] for s in sorted(stations))]
    predictor.reset()
    try:
        body = solve_body(solver, records_to_poses(flat, units), calibration, predictor,
                          anchor=anchor_from_header(take.header), t=t,
                          passive=None if passive is None else passive(t))
    except ValueError as exc:
        raise SessionError(f"take {take.name}: {exc}") from None
    return {"t": t, "rig": body.rig, "take": take, "parts": body.parts, "arms": body.arms, "solve": body}


def scene_frames(scene, t: np.ndarray) -> np.ndarray:
    fps = scene.render.fps / scene.render.fps_base
    return scene.frame_start + (t - t[0]) * fps


def _interp_linear() -> int:
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


def write_action(context, arm_obj, bones: list[str], quats: np.ndarray, root: str, root_loc: np.ndarray,
                 frames: np.ndarray, name: str):
    """An action on ``arm_obj`` with quaternion keys (N frames) for ``bones`` and location keys for ``root``."""
    wm = context.window_manager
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


def bake(context, take_path: str, solver, predictor, arm_obj, action_name: str = "") -> dict:
    from . import rig

    state = rig.PassiveState(arm_obj, solver)   # the in-between bones as animated at each baked frame
    out = solve_take(take_path, solver, predictor,
                     passive=lambda t: state.over_frames(context.scene, arm_obj, scene_frames(context.scene, t)))
    rp = out["rig"]
    frames = scene_frames(context.scene, out["t"])
    name = action_name or out["take"].name
    ad = arm_obj.animation_data
    previous = (ad.action, ad.action_slot if compat.LAYERED_ACTIONS else None) if ad and ad.action else (None, None)
    action = write_action(context, arm_obj, rp.bones, rp.quats, solver.mapping["root"], rp.root_location, frames,
                          name)
    rig.keep_other_channels(*previous, action, arm_obj.animation_data.action_slot if compat.LAYERED_ACTIONS
                            else None, rp.bones)
    scene = context.scene
    scene.frame_end = max(scene.frame_end, int(np.ceil(frames[-1])))
    return {"action": action, "frames": frames, "rig": rp, "t": out["t"], "take": out["take"]}
