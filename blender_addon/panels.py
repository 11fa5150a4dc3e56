"""The 'ArmNet' sidebar tab of the 3D viewport, panels in workflow order."""

from __future__ import annotations

import bpy

from . import session
from .session import STATE

ICONS = {"INFO": 'INFO', "WARNING": 'ERROR', "ERROR": 'CANCEL'}


class _Panel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "ArmNet"


def _status(layout) -> None:
    level, text = STATE.status
    if text:
        layout.label(text=text, icon=ICONS.get(level, 'INFO'))


class ARMNET_PT_device(_Panel, bpy.types.Panel):
    bl_idname = "ARMNET_PT_device"
    bl_label = "Device"
    bl_order = 0

    def draw(self, context):
        layout = self.layout
        s = context.scene.armnet
        p = session.prefs(context)
        col = layout.column()
        if p is not None:
            col.prop(p, "serial_port")
            if p.serial_port == "CUSTOM":
                col.prop(p, "custom_port")
            col.prop(p, "baud")
            if p.serial_port == "EMULATOR":
                col.prop(s, "emulator_task")
                col.prop(s, "emulator_seed")
                col.prop(s, "emulator_faults")
        row = layout.row()
        if STATE.device is None:
            row.operator("armnet.connect", icon='PLUGIN')
        else:
            row.operator("armnet.disconnect", icon='UNLINKED')
            st = session.device_stats()
            box = layout.box()
            box.label(text=f"{STATE.device.port}: {'connected' if st.get('connected') else 'waiting'}")
            box.label(text=f"Rate {st.get('rate_hz', 0.0):.1f} Hz, frames {st.get('frames', 0)}")
            box.label(text=f"Damaged {st.get('damaged', 0)}, dropped {st.get('dropped', 0)}, "
                           f"reconnects {st.get('reconnects', 0)}")
            if st.get("last_error"):
                box.label(text=st["last_error"], icon='ERROR')
        _status(layout)


class ARMNET_PT_calibration(_Panel, bpy.types.Panel):
    bl_idname = "ARMNET_PT_calibration"
    bl_label = "Calibration"
    bl_order = 1

    def draw(self, context):
        layout = self.layout
        s = context.scene.armnet
        row = layout.row(align=True)
        row.prop(s, "user")
        row.prop(s, "user_preset", text="")
        col = layout.column(align=True)
        col.prop(s, "shoulder_half_width")
        col.prop(s, "upper_arm")
        col.prop(s, "forearm")
        row = layout.row()
        row.operator("armnet.calibrate_upright", icon='ARMATURE_DATA')
        row.label(text="initialised" if s.calibrated else "not initialised")
        box = layout.box()
        box.label(text="Sensor offsets (part axes) and stations")
        for part in session.STATION_PARTS:
            r = box.row(align=True)
            r.prop(s, f"offset_{part}")
            r.prop(s, f"station_{part}", text="")
        row = layout.row(align=True)
        row.label(text="Wrist pivot (last take):")
        for side in ("right", "left"):
            row.operator("armnet.wrist_pivot", text=side.title()).side = side
        row = layout.row(align=True)
        row.operator("armnet.save_user", icon='FILE_TICK')
        row.operator("armnet.load_user", icon='FILE_FOLDER')


class ARMNET_PT_rig(_Panel, bpy.types.Panel):
    bl_idname = "ARMNET_PT_rig"
    bl_label = "Rig"
    bl_order = 2

    def draw(self, context):
        from . import rig

        layout = self.layout
        s = context.scene.armnet
        layout.prop(s, "armature")
        row = layout.row()
        row.operator("armnet.detect_bones", icon='VIEWZOOM')
        if s.rig_convention:
            row.label(text=s.rig_convention)
        arm = s.armature
        col = layout.column(align=True)
        for role, prop in rig.ROLE_PROPS.items():
            if arm is not None and arm.type == 'ARMATURE':
                col.prop_search(s, prop, arm.data, "bones")
            else:
                col.prop(s, prop)
        row = layout.row(align=True)
        row.operator("armnet.save_bone_map", icon='EXPORT')
        row.operator("armnet.load_bone_map", icon='IMPORT')
        layout.operator("armnet.reset_inbetween", icon='LOOP_BACK')
        layout.prop(s, "rig_scaling")
        layout.operator("armnet.scale_to_user", icon='FULLSCREEN_ENTER')
        row = layout.row()
        row.prop(s, "drive_camera")
        if s.drive_camera:
            row.prop(s, "head_camera", text="")


class ARMNET_PT_model(_Panel, bpy.types.Panel):
    bl_idname = "ARMNET_PT_model"
    bl_label = "Model"
    bl_order = 3

    def draw(self, context):
        layout = self.layout
        s = context.scene.armnet
        layout.prop(s, "model_path")
        layout.operator("armnet.check_model", icon='CHECKMARK')
        info = session.model_info(s.model_path)
        box = layout.box()
        if "error" in info:
            box.label(text=info["error"], icon='ERROR')
        else:
            box.label(text=f"{info['name']}")
            box.label(text=f"Spec: {info['spec']}")
            box.label(text=f"Inputs: {info['features']}")
            for k, v in list(info.get("training", {}).items())[:4]:
                box.label(text=f"{k}: {v}")
            for k, v in list(info.get("errors", {}).items())[:3]:
                box.label(text=f"{k}: {v}")


class ARMNET_PT_live(_Panel, bpy.types.Panel):
    bl_idname = "ARMNET_PT_live"
    bl_label = "Live"
    bl_order = 4

    def draw(self, context):
        layout = self.layout
        if STATE.live is None:
            row = layout.row()
            row.enabled = STATE.device is not None
            row.operator("armnet.live_start", icon='PLAY')
        else:
            layout.operator("armnet.live_stop", icon='PAUSE')
            live = STATE.live
            layout.label(text=f"{live.frames_applied} frames, model {live.model_label}")
            if live.tick_ms:
                ms = sorted(live.tick_ms[-200:])
                layout.label(text=f"tick {ms[len(ms) // 2]:.2f} ms (median)")
            if live.worker is not None and live.worker.solve_ms:
                ms = sorted(live.worker.solve_ms[-200:])
                layout.label(text=f"solve {ms[len(ms) // 2]:.2f} ms per frame (solver thread)")
        _status(layout)


class ARMNET_PT_record(_Panel, bpy.types.Panel):
    bl_idname = "ARMNET_PT_record"
    bl_label = "Record"
    bl_order = 5

    def draw(self, context):
        layout = self.layout
        s = context.scene.armnet
        col = layout.column(align=True)
        col.prop(s, "take_user")
        col.prop(s, "take_task")
        col.prop(s, "take_session")
        col.prop(s, "take_run")
        col.prop(s, "record_seconds")
        layout.operator("armnet.build_task", icon='MESH_UVSPHERE')
        layout.prop(s, "grasp", toggle=True)
        if STATE.recording is None:
            row = layout.row()
            row.enabled = STATE.device is not None
            row.operator("armnet.record_start", icon='REC')
        else:
            layout.operator("armnet.record_stop", icon='SNAP_FACE')
            rec = STATE.recording
            length = f" of {rec.window.seconds:g}" if rec.window is not None and rec.window.seconds else ""
            layout.label(text=f"{rec.path.name}: {rec.rows} records, {rec.seconds():.1f}{length} s")
        live = STATE.live
        if live is not None and live.elbow_error_cm:
            box = layout.box()
            box.label(text="Elbow error, network vs upper-arm sensor:")
            for side, errs in sorted(live.elbow_error_cm.items()):
                if errs:
                    box.label(text=f"{side}: {errs[-1]:.1f} cm now, {sum(errs) / len(errs):.1f} cm mean "
                                   f"(last {len(errs)} frames)")
        if s.last_take:
            layout.prop(s, "last_take")
        _draw_train(layout, s)
        _data_folder(layout, context)


def _draw_train(layout, s) -> None:
    """The Train step (blender_addon/training.py): takes -> a model in a separate Python with PyTorch."""
    from . import training

    box = layout.box()
    box.label(text="Train from takes", icon='MOD_SKIN')
    job = training.JOB
    if job is not None and job.running:
        box.label(text=job.status_line())
        box.operator("armnet.train_cancel", icon='CANCEL')
        return
    col = box.column(align=True)
    col.prop(s, "train_select")
    col.prop(s, "train_personalise")
    col.prop(s, "train_epochs")
    col.prop(s, "train_out")
    box.operator("armnet.train", icon='PLAY')
    if job is not None:
        box.label(text=job.status_line(), icon='ERROR' if job.error else 'INFO')


def _data_folder(layout, context) -> None:
    """Where takes and users go (user_data), changeable; files left in the old location offered for moving."""
    from . import user_data

    s = context.scene.armnet
    box = layout.box()
    box.prop(s, "data_folder")
    try:
        box.label(text=f"Takes: {user_data.folder('takes', context, create=False)}", icon='FILE_FOLDER')
        old = user_data.legacy_files(context)
    except Exception as exc:  # a bad path must not break the panel
        box.label(text=f"Data folder: {exc}", icon='ERROR')
        return
    if old:
        what = ", ".join(f"{len(v)} {k.replace('_', ' ')}" for k, v in old.items())
        box.label(text=f"{what} in the extension folder (deleted on uninstall)", icon='ERROR')
        box.operator("armnet.move_old_data", icon='FORWARD')


class ARMNET_PT_bake(_Panel, bpy.types.Panel):
    bl_idname = "ARMNET_PT_bake"
    bl_label = "Bake"
    bl_order = 6

    def draw(self, context):
        layout = self.layout
        s = context.scene.armnet
        layout.prop(s, "bake_take")
        layout.prop(s, "bake_action")
        layout.prop(s, "bake_sample_keys")
        layout.operator("armnet.bake", icon='ACTION')


classes = (ARMNET_PT_device, ARMNET_PT_calibration, ARMNET_PT_rig, ARMNET_PT_model, ARMNET_PT_live,
           ARMNET_PT_record, ARMNET_PT_bake)


register, unregister = bpy.utils.register_classes_factory(classes)
