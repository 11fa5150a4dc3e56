"""Blender tests: run under a bpy venv (``make test-blender``), never the dev venv. The built extension zip is
installed once per session into a throwaway Blender user folder with Blender's own operator; every test then
uses the add-on as a user would (operators, scene settings, panels) plus its session module for the tick."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

try:
    import blender_ext_session as ext  # sets BLENDER_USER_RESOURCES before bpy starts
    import bpy
except ImportError as exc:  # the dev venv: these tests belong to the bpy venvs
    raise pytest.UsageError(f"tests/blender need a bpy venv (make bpy-envs): {exc}")

import numpy as np

# Install before any test module imports armnet, so every import of armnet is the extension's bundled wheel.
_ADDON = ext.install(ext.extension_zip())
ext.exit_cleanly_on_old_bpy()


def pytest_sessionfinish(session, exitstatus):
    ext.EXIT_STATUS[0] = int(exitstatus)

LIVE_STATION_MAP = {"torso": 1, "head": 2, "right_hand": 3, "left_hand": 4, "right_upper_arm": 0, "left_upper_arm": 0}
MIXAMO = ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head")


@pytest.fixture(scope="session")
def addon():
    yield _ADDON
    try:
        ext.submodule("session").shutdown()
    except Exception:
        pass


@pytest.fixture(scope="session")
def sess(addon):
    return ext.submodule("session")


def reset_scene():
    for coll in (bpy.data.objects, bpy.data.armatures, bpy.data.actions, bpy.data.meshes, bpy.data.cameras,
                 bpy.data.collections):
        for item in list(coll):
            coll.remove(item)


@pytest.fixture
def scene(addon, sess, tmp_path):
    """An empty scene, a fresh settings block, takes written under tmp_path; the session shut down after."""
    sess.shutdown()
    reset_scene()
    prefs = bpy.context.preferences.addons[ext.MODULE].preferences
    prefs.serial_port = "EMULATOR"
    prefs.takes_folder = str(tmp_path / "takes")
    prefs.default_model = ""
    s = bpy.context.scene.armnet
    for name in ("armature", "head_camera"):
        setattr(s, name, None)
    s.user_preset = "B"
    for part, station in LIVE_STATION_MAP.items():  # an earlier test may have mapped a training session
        setattr(s, f"station_{part}", station)
    s.emulator_task = "rand"
    s.emulator_faults = ""
    s.model_path = ""
    s.rig_scaling = 'KEEP'
    s.drive_camera = False
    s.take_run = 1
    s.grasp = False
    s.data_folder = ""
    bpy.context.scene.render.fps = 30
    bpy.context.scene.frame_start = 1
    yield bpy.context.scene
    sess.shutdown()


def metarig():
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    return bpy.context.object


def mixamo_rig(measurements, name="MixamoRig", prefix="mixamorig:", facing_y=-1.0):
    """A Mixamo-named rig in a T-pose, Z up, facing -Y, whose proportions are the user's (shoulder joints at
    +-l_s from the point between them, upper arm and forearm lengths as measured)."""
    ls, ua, fa = measurements.shoulder_half_width_m, measurements.upper_arm_m, measurements.forearm_m
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    eb = data.edit_bones
    z0 = 1.45

    def bone(n, head, tail, parent=None, connect=False, roll=0.0):
        b = eb.new(prefix + n)
        b.head, b.tail, b.roll = head, tail, roll
        if parent:
            b.parent = eb[prefix + parent]
            b.use_connect = connect
        return b

    bone("Hips", (0, 0, 1.0), (0, 0, 1.1))
    bone("Spine", (0, 0, 1.1), (0, 0, 1.2), "Hips", True)
    bone("Spine1", (0, 0, 1.2), (0, 0, 1.3), "Spine", True)
    bone("Spine2", (0, 0, 1.3), (0, 0, z0), "Spine1", True)
    bone("Neck", (0, 0, z0), (0, 0, 1.55), "Spine2", True)
    bone("Head", (0, 0, 1.55), (0, 0, 1.75), "Neck", True)
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        bone(f"{side}Shoulder", (sx * 0.03, 0, z0), (sx * ls, 0, z0), "Spine2")
        bone(f"{side}Arm", (sx * ls, 0, z0), (sx * (ls + ua), 0, z0), f"{side}Shoulder", True, roll=0.3 * sx)
        bone(f"{side}ForeArm", (sx * (ls + ua), 0, z0), (sx * (ls + ua + fa), 0, z0), f"{side}Arm", True)
        bone(f"{side}Hand", (sx * (ls + ua + fa), 0, z0), (sx * (ls + ua + fa + 0.09), 0, z0), f"{side}ForeArm",
             True, roll=-0.2 * sx)
        bone(f"{side}HandIndex1", (sx * (ls + ua + fa + 0.09), -0.03, z0), (sx * (ls + ua + fa + 0.13), -0.03, z0),
             f"{side}Hand")
        bone(f"{side}HandPinky1", (sx * (ls + ua + fa + 0.08), 0.03, z0), (sx * (ls + ua + fa + 0.11), 0.03, z0),
             f"{side}Hand")
    bpy.ops.object.mode_set(mode='OBJECT')
    return obj


def wait_frames(sess, n_frames: int, timeout_s: float = 20.0, live: bool = True) -> int:
    """Call live_tick like the timer does until ``n_frames`` frames were applied (or seen when not live)."""
    applied = 0
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and applied < n_frames:
        if sess.live_tick(bpy.context):
            applied += 1
        elif not live and sess.STATE.device is not None and sess.STATE.device.frames_seen >= n_frames:
            return n_frames
        if sess.STATE.device is None:
            break
        tick_wait(sess)
    return applied


def tick_wait(sess) -> None:
    """Wait as the add-on's timer does between ticks, but on the session's own events: until the solver thread
    solved a frame (live) or the reader has records (not live), at most one timer interval (a tick must also run
    when nothing comes: that is how a lost device is noticed)."""
    live, dev = sess.STATE.live, sess.STATE.device
    if live is not None and live.worker is not None:
        event = live.worker.solved
    elif dev is not None:
        event = dev.reader.records_ready
    else:
        return
    event.wait(sess.TIMER_INTERVAL_S)
    event.clear()


def world(obj, v) -> np.ndarray:
    m = np.array(obj.matrix_world)
    return m[:3, :3] @ np.asarray(v, float) + m[:3, 3]
