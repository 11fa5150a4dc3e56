"""Operators (``armnet.*``). Each catches every failure and reports it (status bar, Info, panel): no
traceback ever reaches the user."""

from __future__ import annotations

import traceback

import bpy
from bpy.props import EnumProperty, StringProperty

from . import session
from .session import STATE, SessionError


def _guard(op, fn, *args):
    """Run ``fn``; report SessionError/any failure on ``op`` and the panel. Returns (ok, result)."""
    try:
        return True, fn(*args)
    except SessionError as exc:
        msg = str(exc)
    except Exception as exc:  # a bug: still a report, never a crash
        traceback.print_exc()
        msg = f"{type(exc).__name__}: {exc}"
    session.STATE.status = ("ERROR", msg)
    session.STATE.last_error = msg
    op.report({'ERROR'}, msg)
    return False, None


def _run(op, done, fn, *args) -> set:
    """``fn(*args)`` through :func:`_guard`: on success the INFO report ``done(result)`` (None: no report) and
    FINISHED, else CANCELLED (the failure already reported)."""
    ok, result = _guard(op, fn, *args)
    if not ok:
        return {'CANCELLED'}
    if done is not None:
        op.report({'INFO'}, done(result))
    return {'FINISHED'}


def _warn(op, msg: str) -> None:
    """A warning on the operator and the panel's status line."""
    STATE.status = ("WARNING", msg)
    op.report({'WARNING'}, msg)


class ARMNET_OT_report(bpy.types.Operator):
    """Show a message in the status bar (used by the timer, which cannot report itself)"""
    bl_idname = "armnet.report"
    bl_label = "ArmNet Report"
    bl_options = {'INTERNAL'}

    level: EnumProperty(items=[(k, k, "") for k in ("INFO", "WARNING", "ERROR")], default="INFO")
    message: StringProperty()

    def execute(self, context):
        self.report({self.level}, self.message)
        return {'FINISHED'}


class ARMNET_OT_connect(bpy.types.Operator):
    """Open the serial port (or start the emulator) and read the tracker in the background"""
    bl_idname = "armnet.connect"
    bl_label = "Connect"
    bl_options = {'UNDO'}  # an undo step; no redo panel (it acts on the device)

    port: StringProperty(name="Port", default="", description="Override the preferences' port")

    def execute(self, context):
        return _run(self, lambda dev: f"Connecting to {dev.port}", session.connect, context, self.port or None)


class ARMNET_OT_disconnect(bpy.types.Operator):
    """Stop live and recording and close the device"""
    bl_idname = "armnet.disconnect"
    bl_label = "Disconnect"

    def execute(self, context):
        session.disconnect()
        return {'FINISHED'}


class ARMNET_OT_calibrate_upright(bpy.types.Operator):
    """Sit-upright initialisation: the torso correction from the torso sensor's current orientation"""
    bl_idname = "armnet.calibrate_upright"
    bl_label = "Sit Upright"
    bl_options = {'UNDO'}  # an undo step; no redo panel (it acts on the device)

    def execute(self, context):
        return _run(self, lambda _: "Upright orientation taken", session.upright_from_device, context.scene.armnet)


class ARMNET_OT_wrist_pivot(bpy.types.Operator):
    """The hand sensor's offset to the wrist from the last take, recorded with the forearm resting and the hand
    waving about the wrist for a few seconds"""
    bl_idname = "armnet.wrist_pivot"
    bl_label = "Wrist Pivot"
    bl_options = {'UNDO'}  # the scene's offset is an undo step; no redo panel (it also sets the running session)

    side: EnumProperty(name="Hand", items=(("right", "Right", ""), ("left", "Left", "")), default="right")

    def execute(self, context):
        s = context.scene.armnet

        def done(result) -> str:
            part, fit = result
            o = getattr(s, f"offset_{part}")
            return (f"{part} offset from the wrist pivot: {', '.join(f'{x * 100:.1f}' for x in o)} cm "
                    f"(wrist fixed to {fit.rms_m * 100:.2f} cm RMS over {fit.frames} samples)")

        return _run(self, done, session.wrist_pivot_from_take, s, self.side, s.last_take)


class ARMNET_OT_save_user(bpy.types.Operator):
    """Save this user's measurements and sensor offsets"""
    bl_idname = "armnet.save_user"
    bl_label = "Save User"

    def execute(self, context):
        return _run(self, lambda path: f"Saved {path.name}", session.save_user, context.scene.armnet)


class ARMNET_OT_load_user(bpy.types.Operator):
    """Load this user's saved measurements and sensor offsets"""
    bl_idname = "armnet.load_user"
    bl_label = "Load User"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        return _run(self, lambda path: f"Loaded {path.name}", session.load_user, context.scene.armnet)


class ARMNET_OT_detect_bones(bpy.types.Operator):
    """Find the rig's bones for every role from known naming conventions"""
    bl_idname = "armnet.detect_bones"
    bl_label = "Detect Bones"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        from . import rig

        s = context.scene.armnet
        ok, arm = _guard(self, rig.check_armature, s)
        if not ok:
            return {'CANCELLED'}
        det = rig.detect_into_settings(arm, s)
        if det.missing:
            _warn(self, f"{det.label}: rig bones missing for {', '.join(det.missing)}")
        else:
            self.report({'INFO'}, f"Mapped as {det.label}")
        return {'FINISHED'}


class ARMNET_OT_scale_to_user(bpy.types.Operator):
    """Scale the armature object so its arms are as long as the user's"""
    bl_idname = "armnet.scale_to_user"
    bl_label = "Scale Rig to User"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        s = context.scene.armnet

        def run():
            arm, solver = session.build_solver(s, session.measurements_from_settings(s))
            k = arm.scale[0] / solver.motion_scale if arm.scale[0] else 1.0
            arm.scale = (k, k, k)
        return _run(self, None, run)


class ARMNET_OT_check_model(bpy.types.Operator):
    """Load the model and check it against its declared specification"""
    bl_idname = "armnet.check_model"
    bl_label = "Check Model"

    def execute(self, context):
        return _run(self, lambda label: f"Model OK: {label}", session.swap_model, context.scene.armnet.model_path)


class ARMNET_OT_live_start(bpy.types.Operator):
    """Animate the rig live from the tracker (Esc stops)"""
    bl_idname = "armnet.live_start"
    bl_label = "Start Live"
    bl_options = {'UNDO'}  # an undo step; no redo panel (it acts on the device)

    _timer = None

    def execute(self, context):
        ok, _ = _guard(self, session.start_live, context)
        if not ok:
            return {'CANCELLED'}
        if context.window is None or bpy.app.background:
            return {'FINISHED'}  # headless: bpy.app.timers drives live_tick
        wm = context.window_manager
        self._timer = wm.event_timer_add(session.TIMER_INTERVAL_S, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def invoke(self, context, event):
        return self.execute(context)

    def modal(self, context, event):
        if STATE.live is None:
            self._finish(context)
            return {'FINISHED'}
        if event.type == 'ESC' and event.value == 'PRESS':
            session.stop_live("Live stopped (Esc)")
            self._finish(context)
            return {'FINISHED'}  # the undo step: the rig as live left it
        if event.type == 'G' and event.value in {'PRESS', 'RELEASE'} and not (event.shift or event.ctrl or
                                                                             event.alt or event.oskey):
            context.scene.armnet.grasp = event.value == 'PRESS'
            return {'RUNNING_MODAL'}  # the grasp key is ours while live: it must not also move the selection
        if event.type == 'TIMER':
            session.live_tick(context)
        return {'PASS_THROUGH'}

    def _finish(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None


class ARMNET_OT_live_stop(bpy.types.Operator):
    """Stop the live animation (the device stays connected)"""
    bl_idname = "armnet.live_stop"
    bl_label = "Stop Live"

    def execute(self, context):
        session.stop_live("Live stopped")
        return {'FINISHED'}


class ARMNET_OT_build_task(bpy.types.Operator):
    """Build the thesis task scene for the Record panel's task in front of the rig"""
    bl_idname = "armnet.build_task"
    bl_label = "Build Task Scene"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        from . import tasks

        s = context.scene.armnet

        def run():
            meas = session.measurements_from_settings(s)
            arm, solver = session.build_solver(s, meas)
            info = tasks.build_scene(context, s.take_task, meas, solver, arm)
            STATE.task_runtime = tasks.TaskRuntime(context.scene, STATE)
            return info
        return _run(self, lambda info: f"{info['task']}: {info['objects']} objects", run)


class ARMNET_OT_record_start(bpy.types.Operator):
    """Record every tracker record to a take"""
    bl_idname = "armnet.record_start"
    bl_label = "Record"
    bl_options = {'UNDO'}  # an undo step; no redo panel (it acts on the device)

    def execute(self, context):
        return _run(self, lambda rec: f"Recording {rec.path.name}", session.start_recording, context)


class ARMNET_OT_record_stop(bpy.types.Operator):
    """Stop recording and close the take"""
    bl_idname = "armnet.record_stop"
    bl_label = "Stop Recording"
    bl_options = {'UNDO'}  # an undo step; no redo panel (it acts on the device)

    def execute(self, context):
        path = session.stop_recording()
        if path is not None:
            context.scene.armnet.bake_take = str(path)
            self.report({'INFO'}, f"Take {path.name} saved")
        return {'FINISHED'}


class ARMNET_OT_bake(bpy.types.Operator):
    """Bake a take into an action on the rig"""
    bl_idname = "armnet.bake"
    bl_label = "Bake Take"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        from . import bake

        s = context.scene.armnet

        def run():
            path = bpy.path.abspath(s.bake_take or s.last_take).rstrip("/\\")
            if not path:
                raise SessionError("choose a take to bake")
            from armnet.body import Calibration
            from armnet.takes import TakeError, read_header

            try:
                header = read_header(path)
            except (TakeError, OSError) as exc:
                raise SessionError(f"take {path}: {exc}") from None
            # a take without a calibration (``armnet record``) bakes with the scene's, and the report says so
            cal = (Calibration.from_dict(header["calibration"]) if header.get("calibration")
                   else session.calibration_from_settings(s))
            arm, solver = session.build_solver(s, cal.measurements)
            predictor, _ = session.load_model(s.model_path)
            return bake.bake(context, path, solver, predictor, arm, s.bake_action,
                             sample_keys=bool(getattr(s, "bake_sample_keys", False)), calibration=cal)
        return _run(self, lambda out: out["report"], run)


class ARMNET_OT_save_bone_map(bpy.types.Operator):
    """Save the Rig panel's bone mapping as a JSON preset (also usable as `armnet predict --rig FILE`)"""
    bl_idname = "armnet.save_bone_map"
    bl_label = "Save Bone Map"

    filepath: StringProperty(subtype='FILE_PATH')
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = "bone_map.json"
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        from . import rig

        return _run(self, lambda path: f"Saved bone map {path}", rig.save_bone_map, context.scene.armnet,
                    bpy.path.abspath(self.filepath))


class ARMNET_OT_load_bone_map(bpy.types.Operator):
    """Load a bone-mapping JSON preset into the Rig panel"""
    bl_idname = "armnet.load_bone_map"
    bl_label = "Load Bone Map"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(subtype='FILE_PATH')
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        from . import rig

        ok, missing = _guard(self, rig.load_bone_map, context.scene.armnet, bpy.path.abspath(self.filepath))
        if not ok:
            return {'CANCELLED'}
        if missing:
            _warn(self, f"Loaded bone map; bones not in the rig: {', '.join(missing)}")
        else:
            self.report({'INFO'}, "Loaded bone map")
        return {'FINISHED'}


class ARMNET_OT_reset_inbetween(bpy.types.Operator):
    """Put the bones ArmNet does not drive (spine segments, clavicles, neck, ...) back to rest and key them there
    (their animation is removed)"""
    bl_idname = "armnet.reset_inbetween"
    bl_label = "Reset In-between Bones"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        from . import rig

        def run():
            s = context.scene.armnet
            arm, solver = session.build_solver(s, session.measurements_from_settings(s))
            return rig.reset_inbetween(arm, solver, context.scene.frame_current)
        return _run(self, lambda names: f"{len(names)} in-between bones at rest and keyed", run)


class ARMNET_OT_move_old_data(bpy.types.Operator):
    """Move takes and saved users left in the extension's folder (deleted on uninstall) to the data folder"""
    bl_idname = "armnet.move_old_data"
    bl_label = "Move to Data Folder"

    def execute(self, context):
        from . import user_data

        ok, out = _guard(self, user_data.move_legacy, context)
        if not ok:
            return {'CANCELLED'}
        moved, problems = out
        for msg in problems:
            self.report({'WARNING'}, msg)
        where = moved[0].parent.parent if moved else user_data.data_folder(context)
        self.report({'INFO'}, f"Moved {len(moved)} files to {where}")
        return {'FINISHED'}


classes = (ARMNET_OT_report, ARMNET_OT_connect, ARMNET_OT_disconnect, ARMNET_OT_calibrate_upright,
           ARMNET_OT_wrist_pivot, ARMNET_OT_save_user, ARMNET_OT_load_user, ARMNET_OT_detect_bones,
           ARMNET_OT_scale_to_user, ARMNET_OT_check_model, ARMNET_OT_live_start, ARMNET_OT_live_stop, ARMNET_OT_build_task,
           ARMNET_OT_record_start, ARMNET_OT_record_stop, ARMNET_OT_bake, ARMNET_OT_move_old_data,
           ARMNET_OT_save_bone_map, ARMNET_OT_load_bone_map, ARMNET_OT_reset_inbetween)


register, unregister = bpy.utils.register_classes_factory(classes)
