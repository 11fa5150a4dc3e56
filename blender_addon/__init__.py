"""ArmNet for Blender: animate a character's upper body live from Polhemus FASTRAK sensors (head, torso, both
hands), with a small neural network standing in for the upper-arm sensors.

This package holds no math: armnet (bundled as a wheel) reads the tracker, solves the arms and turns them into
bone rotations (armnet.rig_pose); the add-on maps those onto Blender data. See docs/blender.md.
"""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.app.handlers import persistent

from . import compat

# Before anything imports a bundled binary package (Blender 4.2.0 may have installed another Python's wheel).
try:
    compat.ensure_matching_wheels(Path(__file__).parent,
                                  bpy.utils.extension_path_user(__package__, path="python-wheels", create=True))
except ValueError:  # not installed as an extension (a plain add-on folder): no bundled wheels to check
    pass

from . import ops, panels, props, session, training  # noqa: E402


@persistent
def _on_load_pre(*_args):
    session.shutdown("Live session ended: a file is being loaded")


@persistent
def _on_undo_redo(*_args):
    session.rebind_after_undo()


_HANDLERS = (("load_pre", _on_load_pre), ("undo_post", _on_undo_redo), ("redo_post", _on_undo_redo))
_modules = (props, ops, training, panels)


def register():
    for m in _modules:
        m.register()
    for name, fn in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if fn not in handlers:
            handlers.append(fn)


def unregister():
    session.shutdown("Live session ended: ArmNet disabled")
    for name, fn in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if fn in handlers:
            handlers.remove(fn)
    for m in reversed(_modules):
        m.unregister()
