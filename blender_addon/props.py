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

_port_items_cache: list = []


def _port_items(self, context):
    items = [(EMULATOR, "Emulator", "ArmNet's built-in FASTRAK emulator on a pseudo-terminal")]
    try:
        from serial.tools import list_ports

        for p in sorted(list_ports.comports(), key=lambda p: p.device):
            items.append((p.device, p.device, p.description or p.device))
    except Exception:
        pass
    items.append((CUSTOM, "Other...", "Type the device path"))
    _port_items_cache[:] = items  # Blender needs the strings kept alive
    return _port_items_cache


class ArmNetPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    serial_port: EnumProperty(name="Serial port", items=_port_items, description="The FASTRAK's serial port")
    custom_port: StringProperty(name="Device", default="/dev/ttyUSB0", description="Serial device path")
    baud: EnumProperty(name="Baud rate", items=[(b, b, "") for b in BAUDS], default="115200")
    default_model: StringProperty(name="Default model", subtype='FILE_PATH', default="",
                                  description="ONNX arm model used when a scene names none (empty: shipped model)")
    takes_folder: StringProperty(name="Takes folder", subtype='DIR_PATH', default="",
                                 description="Where takes are recorded (empty: the extension's user folder)")
    training_python: StringProperty(
        name="Training Python", subtype='FILE_PATH', default="",
        description="A Python executable with ArmNet's 'training' package (PyTorch) installed, e.g. "
                    "<checkout>/.venv/bin/python; the Train step runs it (Blender's own Python never imports torch)")

    def port_name(self) -> str:
        if self.serial_port == CUSTOM:
            return self.custom_port
        return self.serial_port or EMULATOR

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "serial_port")
        if self.serial_port == CUSTOM:
            layout.prop(self, "custom_port")
        layout.prop(self, "baud")
        layout.prop(self, "default_model")
        layout.prop(self, "takes_folder")
        layout.prop(self, "training_python")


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
    "emulator_task": EnumProperty(name="Emulated task", items=TASKS, default="rand"),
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
    "live_running": BoolProperty(name="Live", default=False, options={'SKIP_SAVE'}),
    # Record
    "take_user": StringProperty(name="User", default=""),
    "take_task": EnumProperty(name="Task", items=TASKS, default="rand"),
    "take_session": IntProperty(name="Session", default=1, min=1),
    "take_run": IntProperty(name="Run", default=1, min=1),
    "recording": BoolProperty(name="Recording", default=False, options={'SKIP_SAVE'}),
    "last_take": StringProperty(name="Last take", subtype='DIR_PATH', default=""),
    "grasp": BoolProperty(name="Grasp", default=False, description="Hold the nearest cylinder (or press G)"),
    # Bake
    "bake_take": StringProperty(name="Take", subtype='DIR_PATH', default="",
                                description="A .take folder to bake onto the rig"),
    "bake_action": StringProperty(name="Action", default="", description="Action name (empty: the take's name)"),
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
