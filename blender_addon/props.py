"""Scene settings (``scene.armnet``) and add-on preferences."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty,
                       PointerProperty, StringProperty)

from armnet import rig_names
from armnet.body import THESIS_USERS

EMULATOR = "EMULATOR"
CUSTOM = "CUSTOM"
BAUDS = ("9600", "19200", "38400", "57600", "115200")
TASKS = (("rand", "rand: sphere grid", "Touch the spheres of a grid in random order (both hands)"),
         ("rot", "rot: cylinders", "Grasp, carry and turn five cylinders onto a sphere"),
         ("highrot", "highrot: raised cylinders", "The rot task with the cylinders raised"))
EMULATOR_TASKS = TASKS + (("wrist_pivot", "wrist pivot: right hand",
                           "The forearm resting, the right hand waving about the wrist (Calibration: Wrist Pivot)"),)

_port_items_cache: list = []


def _port_list(self) -> list[tuple[str, str, str, int]]:
    """The emulator, the ports present now, the stored port even while it is unplugged, and "Other..."; each
    numbered by its position (the number is never stored: see ``port``)."""
    items = [(EMULATOR, "Emulator", "ArmNet's built-in FASTRAK emulator")]
    try:
        from serial.tools import list_ports

        for p in sorted(list_ports.comports(), key=lambda p: p.device):
            items.append((p.device, p.device, p.description or p.device))
    except Exception:
        pass
    stored = getattr(self, "port", "") or EMULATOR
    if stored not in {i[0] for i in items} and stored != CUSTOM:
        items.append((stored, f"{stored} (not found)", "The chosen port is not present now"))
    items.append((CUSTOM, "Other...", "Type the device path"))
    return [(ident, name, desc, i) for i, (ident, name, desc) in enumerate(items)]


def _port_items(self, context):
    _port_items_cache[:] = _port_list(self)
    return _port_items_cache  # Blender needs the strings kept alive


def _port_get(self) -> int:
    stored = self.port or EMULATOR
    return next((i[3] for i in _port_list(self) if i[0] == stored), 0)


def _port_set(self, value: int) -> None:
    self.port = next((i[0] for i in _port_list(self) if i[3] == value), EMULATOR)


class ArmNetPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    # The choice is kept by name (a dynamic enum stores an index, which changes as ports come and go).
    port: StringProperty(name="Port", default=EMULATOR,
                         description="The chosen port: EMULATOR, CUSTOM or a device path")
    serial_port: EnumProperty(name="Serial port", items=_port_items, get=_port_get, set=_port_set,
                              description="The FASTRAK's serial port")
    custom_port: StringProperty(name="Device", default="/dev/ttyUSB0", description="Serial device path")
    baud: EnumProperty(name="Baud rate", items=[(b, b, "") for b in BAUDS], default="115200")
    default_model: StringProperty(name="Default model", subtype='FILE_PATH', default="",
                                  description="ONNX arm model used when a scene names none (empty: shipped model)")
    data_folder: StringProperty(name="Data folder", subtype='DIR_PATH', default="",
                                description="User-wide folder for takes, saved users and bone maps (empty: "
                                            "ARMNET_DATA_DIR, else the platform's per-user data folder)")
    takes_folder: StringProperty(name="Takes folder", subtype='DIR_PATH', default="",
                                 description="Where takes are recorded (empty: the data folder's takes/)")
    training_python: StringProperty(
        name="Training Python", subtype='FILE_PATH', default="",
        description="A Python executable with ArmNet's 'training' package (PyTorch) installed, e.g. "
                    "<checkout>/.venv/bin/python; the Train step runs it (Blender's own Python never imports torch)")

    def port_name(self) -> str:
        if self.port == CUSTOM:
            return self.custom_port
        return self.port or EMULATOR

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "serial_port")
        if self.serial_port == CUSTOM:
            layout.prop(self, "custom_port")
        layout.prop(self, "baud")
        layout.prop(self, "default_model")
        layout.prop(self, "data_folder")
        layout.prop(self, "takes_folder")
        layout.prop(self, "training_python")


def _state():
    from .session import STATE

    return STATE


def _apply_preset(self, context):
    m = THESIS_USERS.get(self.user_preset)
    if m is not None:
        self.shoulder_half_width, self.upper_arm, self.forearm = m.shoulder_half_width_m, m.upper_arm_m, m.forearm_m
        self.user = self.user_preset


def _is_armature(self, obj):
    return obj.type == 'ARMATURE'


def _is_camera(self, obj):
    return obj.type == 'CAMERA'


def _bone_prop(role: str):
    return StringProperty(name=role.replace("_", " ").title(), default="",
                          description=f"Bone for the {role.replace('_', ' ')} role")


_annotations = {
    # Device
    "emulator_task": EnumProperty(name="Emulated task", items=EMULATOR_TASKS, default="rand"),
    "emulator_seed": IntProperty(name="Seed", default=0, min=0),
    "emulator_faults": StringProperty(name="Faults", default="",
                                      description="Emulator fault schedule, e.g. garbage@2:64,cable@5:1"),
    # Calibration
    "user": StringProperty(name="User", default="B"),
    "user_preset": EnumProperty(name="Thesis user", items=[(k, k, f"Table A.1 user {k}") for k in THESIS_USERS],
                                default="B", update=_apply_preset),
    "shoulder_half_width": FloatProperty(name="Shoulder half-width", default=0.225, min=0.05, max=0.5,
                                         unit='LENGTH', precision=3),
    "upper_arm": FloatProperty(name="Upper arm", default=0.34, min=0.1, max=0.8, unit='LENGTH', precision=3),
    "forearm": FloatProperty(name="Forearm", default=0.26, min=0.1, max=0.8, unit='LENGTH', precision=3),
    "calibrated": BoolProperty(name="Upright initialised", default=False),
    "torso_correction": FloatVectorProperty(name="Torso correction", size=9,
                                            default=(1, 0, 0, 0, 1, 0, 0, 0, 1)),
    # Rig
    "armature": PointerProperty(name="Armature", type=bpy.types.Object, poll=_is_armature),
    "rig_convention": StringProperty(name="Detected", default=""),
    "rig_scaling": EnumProperty(name="Proportions", items=(
        ('KEEP', "Keep proportions", "The rig keeps its size; motion is scaled to it"),
        ('USER', "Scale to user", "Scale the armature object so its arms are the user's length")), default='KEEP'),
    "drive_camera": BoolProperty(name="First-person camera", default=False),
    "head_camera": PointerProperty(name="Camera", type=bpy.types.Object, poll=_is_camera),
    # Model
    "model_path": StringProperty(name="Model", subtype='FILE_PATH', default="",
                                 description="ONNX arm model (empty: the preferences' default)"),
    # Live
    "live_running": BoolProperty(name="Live", description="Live is running (read-only)",
                                 get=lambda self: _state().live is not None),
    # Record
    "take_user": StringProperty(name="User", default=""),
    "take_task": EnumProperty(name="Task", items=TASKS, default="rand"),
    "take_session": IntProperty(name="Session", default=1, min=1),
    "take_run": IntProperty(name="Run", default=1, min=1),
    "record_seconds": FloatProperty(
        name="Stop after (s)", default=0.0, min=0.0, soft_max=600.0,
        description="End the take by itself after this many seconds on the records' clock (0: at Stop). E.g. a "
                    "calibration session: 60 s with the upper-arm sensor, then Train with Personalise"),
    "recording": BoolProperty(name="Recording", description="A take is being recorded (read-only)",
                              get=lambda self: _state().recording is not None),
    "data_folder": StringProperty(name="Data folder", subtype='DIR_PATH', default="",
                                  description="This file's folder for takes, saved users and bone maps; survives "
                                              "uninstalling ArmNet (empty: the preferences' data folder; "
                                              "//ArmNet: beside the .blend)"),
    "last_take": StringProperty(name="Last take", subtype='DIR_PATH', default=""),
    "grasp": BoolProperty(name="Grasp", default=False, description="Hold the nearest cylinder (or press G)"),
    # Bake
    "bake_take": StringProperty(name="Take", subtype='DIR_PATH', default="",
                                description="A .take folder to bake onto the rig"),
    "bake_action": StringProperty(name="Action", default="", description="Action name (empty: the take's name)"),
    "bake_sample_keys": BoolProperty(name="Keys at device samples", default=False,
                                     description="Key the device's own samples (fractional frames) instead of one "
                                                 "key per scene frame"),
}
from armnet.virtual_sensors import Placement  # noqa: E402  (the default mounting the emulator also uses)

_DEFAULT_OFFSETS = Placement().offsets
# the station map: live parts plus the upper arms a training session wears instead of one of them (0 = none)
for _part in ("torso", "head", "right_hand", "left_hand", "right_upper_arm", "left_upper_arm"):
    _annotations[f"offset_{_part}"] = FloatVectorProperty(
        name=_part.replace("_", " ").title(), size=3, unit='LENGTH',
        default=tuple(float(v) for v in _DEFAULT_OFFSETS[_part]),
        description="Sensor offset O in the part's axes (X left, Y up, Z forward)")
    _annotations[f"station_{_part}"] = IntProperty(
        name="Station", min=0, max=4, default={"torso": 1, "head": 2, "right_hand": 3, "left_hand": 4}.get(_part, 0),
        description="FASTRAK station of this sensor (0: not worn). A training session trades a receiver for an "
                    "upper-arm sensor, the ground truth the network learns")
# Train (blender_addon/training.py)
_annotations["train_select"] = StringProperty(
    name="Set", default="", description="Thesis set name of the takes to train on, e.g. B-rot-1,2 (empty: all)")
_annotations["train_personalise"] = BoolProperty(
    name="Personalise", default=True,
    description="Fine-tune the current model on the takes (off: train a new network from scratch)")
_annotations["train_epochs"] = IntProperty(name="Epochs", default=0, min=0, max=1000,
                                           description="Most epochs (0: the training default)")
_annotations["train_out"] = StringProperty(
    name="Output", subtype='FILE_PATH', default="",
    description="Model file to write (empty: <takes folder>/models/<user>-<set>.onnx)")
for _role in rig_names.ROLES:
    _annotations[f"bone_{_role}"] = _bone_prop(_role)

ArmNetSettings = type("ArmNetSettings", (bpy.types.PropertyGroup,), {"__annotations__": _annotations})

classes = (ArmNetPreferences, ArmNetSettings)


_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.Scene.armnet = PointerProperty(type=ArmNetSettings)


def unregister():
    del bpy.types.Scene.armnet
    _unregister_classes()
