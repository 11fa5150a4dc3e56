"""The session's state: one session at a time, held in :data:`STATE` (the device, live, the take being recorded),
and the status messages (:func:`notify`). Every failure becomes a :class:`SessionError` or a status message;
nothing raises into Blender.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from armnet.body import Calibration
from armnet.poses import Poses
from armnet.rig_pose import RigSolver

from .. import rig as rigmod

ADDON = __package__.rpartition(".")[0]  # the add-on's package: its preferences are registered under it
EMULATOR = "EMULATOR"
LIVE_PARTS = ("torso", "head", "right_hand", "left_hand")
UPPER_ARMS = ("right_upper_arm", "left_upper_arm")
STATION_PARTS = LIVE_PARTS + UPPER_ARMS  # the station map: a training session wears an upper-arm sensor
TAKE_UNITS = {"inches": "in", "cm": "cm"}
CONNECT_TIMEOUT_S = 8.0     # emulator: no first frame within this is "device not answering"
CONNECT_TIMEOUT_DEVICE_S = 30.0  # a real FASTRAK may need the reader's ^Y reset (about 10 s self-test) first
GIL_SWITCH_S = 0.0005      # the interpreter's thread switch interval while the solver thread runs
LOST_TIMEOUT_S = 3.0        # no new frame for this long during a session: the device is lost, the session ends


class SessionError(RuntimeError):
    """Something the user must fix, worded for the status bar."""


@dataclass
class Device:
    port: str
    reader: object
    units: str
    calibration: Calibration | None
    emulator: object | None = None
    capture: object | None = None          # emulator only: armnet.virtual_sensors.VirtualCapture (ground truth)
    started: float = field(default_factory=time.monotonic)
    anchor: Poses | None = None            # the stage frame (torso at rest), shared by live, takes and bake
    last_frame: object = None
    last_frame_at: float = 0.0
    frames_seen: int = 0
    damaged_reported: int = 0
    connect_timeout_s: float = CONNECT_TIMEOUT_S


@dataclass
class Live:
    predictor: object
    model_label: str
    solver: RigSolver
    writer: rigmod.PoseWriter
    armature: object
    camera: object | None
    anchor: Poses | None = None
    armature_name: str = ""
    camera_name: str = ""
    frames_applied: int = 0
    tick_ms: list = field(default_factory=list)
    elbow_error_cm: dict = field(default_factory=dict)  # side -> errors vs the worn upper-arm sensor (Record panel)
    worker: object | None = None               # SolveThread
    applied_seq: int = 0
    last: dict = field(default_factory=dict)   # the newest frame and its solve (see live_tick)
    passive_state: object | None = None        # rig.PassiveState: the in-between bones' pose, read each tick
    passive: np.ndarray | None = None          # (1,P,4,4) their newest local transforms, for the solver thread


@dataclass
class Recording:
    writer: object
    path: Path
    rows: int = 0
    t0: float = field(default_factory=time.time)
    first_arrival_s: float | None = None   # the take's first record: events before it are not the take's
    window: object | None = None           # armnet.takes.RecordWindow: the take's length (Stop after), or None
    last_arrival_s: float | None = None

    def append(self, records) -> None:
        if self.window is not None:
            records = self.window.keep(records)
        if records and self.first_arrival_s is None:
            self.first_arrival_s = float(records[0].arrival_s)
        if records:
            self.rows = self.writer.append(records)
            self.last_arrival_s = float(records[-1].arrival_s)

    @property
    def full(self) -> bool:
        """The take has its Stop-after seconds (on the records' clock): the main-thread tick stops it."""
        return self.window is not None and bool(self.window.done)

    def seconds(self) -> float:
        """Seconds recorded so far on the records' clock (0 before the first record)."""
        if self.first_arrival_s is None or self.last_arrival_s is None:
            return 0.0
        return self.last_arrival_s - self.first_arrival_s


@dataclass
class State:
    device: Device | None = None
    live: Live | None = None
    recording: Recording | None = None
    status: tuple[str, str] = ("INFO", "Not connected")
    last_error: str = ""
    timer_running: bool = False
    model_cache: dict = field(default_factory=dict)
    task_runtime: object | None = None
    rec_lock: object = field(default_factory=threading.Lock)   # the take writer between the solver thread and us


STATE = State()


# ----------------------------------------------------------------------------------------------------- messages
def notify(level: str, text: str) -> None:
    """A message for the status bar and the panels (level INFO, WARNING or ERROR)."""
    STATE.status = (level, text)
    if level == "ERROR":
        STATE.last_error = text
    print(f"ArmNet {level}: {text}")
    if not bpy.app.background:
        try:
            bpy.ops.armnet.report(level=level, message=text)
        except Exception:
            pass
        _redraw()


def _redraw() -> None:
    try:
        for window in bpy.context.window_manager.windows:
            for area in window.screen.areas:
                if area.type == 'VIEW_3D':
                    area.tag_redraw()
    except Exception:
        pass


def prefs(context=None):
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON)
    return addon.preferences if addon else None
