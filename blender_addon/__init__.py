"""ArmNet for Blender: animate a character's upper body live from Polhemus FASTRAK sensors (head, torso, both
hands), with a small neural network standing in for the upper-arm sensors.

This package holds no math: armnet (bundled as a wheel) reads the tracker, solves the arms and turns them into
bone rotations (armnet.rig_pose); the add-on maps those onto Blender data. See docs/blender.md.
"""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from . import ops, panels, props, session


@persistent
def _on_load_pre(*_args):
    session.shutdown("Live session ended: a file is being loaded")


_modules = (props, ops, panels)


def register():
    for m in _modules:
        m.register()
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_on_load_pre)


def unregister():
    session.shutdown("Live session ended: ArmNet disabled")
    if _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
    for m in reversed(_modules):
        m.unregister()
