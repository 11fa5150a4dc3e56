"""The live session: the device (a FASTRAK or the built-in emulator) read on armnet's background thread, and
``live_tick`` which, on Blender's main thread, drains the records (into the take when recording) and applies only
the newest complete frame to the rig. Nothing here blocks: every call into the reader returns at once.

One session at a time, held in :data:`STATE`. Every failure becomes a :class:`SessionError` or a status message
(:func:`notify`); nothing raises into Blender.
"""

from __future__ import annotations

import json
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from armnet.arms import sensor_elbows
from armnet.body import Calibration, Measurements, SensorOffset, part_poses, torso_frame, upright_correction
from armnet.names import path_in
from armnet.poses import Poses
from armnet.rig_pose import BodySolve, RigError, RigSolver, solve_body, stage_anchor

from . import rig as rigmod

EMULATOR = "EMULATOR"
LIVE_PARTS = ("torso", "head", "right_hand", "left_hand")
UPPER_ARMS = ("right_upper_arm", "left_upper_arm")
STATION_PARTS = LIVE_PARTS + UPPER_ARMS  # the station map: a training session wears an upper-arm sensor
DEFAULT_STATIONS = {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"}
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

    def append(self, records) -> None:
        if records and self.first_arrival_s is None:
            self.first_arrival_s = float(records[0].arrival_s)
        self.rows = self.writer.append(records)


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
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon else None


# ----------------------------------------------------------------------------------------------- calibration
def measurements_from_settings(s) -> Measurements:
    try:
        return Measurements(float(s.shoulder_half_width), float(s.upper_arm), float(s.forearm))
    except ValueError as exc:
        raise SessionError(f"user measurements: {exc}") from None


def calibration_from_settings(s) -> Calibration:
    offsets = {}
    for part in STATION_PARTS:
        offsets[part] = SensorOffset(offset_m=np.array(getattr(s, f"offset_{part}"), float))
    corr = np.array(s.torso_correction, float).reshape(3, 3) if s.calibrated else np.eye(3)
    stations = {}
    for part in STATION_PARTS:
        k = int(getattr(s, f"station_{part}"))
        if k > 0 and k in stations:
            raise SessionError(f"station map: station {k} is both {stations[k]} and {part}")
        if k > 0:
            stations[k] = part
    try:
        return Calibration(measurements_from_settings(s), stations, offsets, corr)
    except ValueError as exc:
        raise SessionError(f"calibration: {exc}") from None


def calibration_to_settings(cal: Calibration, s) -> None:
    m = cal.measurements
    s.shoulder_half_width, s.upper_arm, s.forearm = m.shoulder_half_width_m, m.upper_arm_m, m.forearm_m
    for part in STATION_PARTS:
        setattr(s, f"offset_{part}", tuple(cal.offset(part).offset_m))
        station = next((k for k, v in cal.stations.items() if v == part), 0)
        setattr(s, f"station_{part}", station)
    s.torso_correction = tuple(np.asarray(cal.torso_correction, float).reshape(9))
    s.calibrated = True


def upright_from_device(s) -> np.ndarray:
    """Sit-upright initialisation: the torso correction [C] from the newest torso sensor orientation."""
    dev = STATE.device
    if dev is None:
        raise SessionError("connect the device first")
    frame = dev.reader.latest_frame()
    if frame is None:
        raise SessionError("no frame from the device yet")
    from armnet.fastrak.sensor_poses import records_to_poses

    station = int(s.station_torso)
    if station not in frame:
        raise SessionError(f"no torso sensor on station {station}")
    poses = records_to_poses([frame[station]], dev.units)[station]
    cal = calibration_from_settings(s)
    c = upright_correction(poses.rot, cal.offset("torso").axes)
    s.torso_correction = tuple(c.reshape(9))
    s.calibrated = True
    dev.calibration = calibration_from_settings(s)
    torso = part_poses({station: poses}, dev.calibration).get("torso")
    if torso is not None:
        dev.anchor = stage_anchor(torso)
    return c


def users_dir() -> Path:
    from . import user_data

    return user_data.folder("users")


def user_file(s) -> tuple[str, Path]:
    """The user name (text field, stored in the .blend: data, validated) and its ``.json`` inside the users
    folder; SessionError for a name such as ``../../x`` or an absolute path."""
    name = s.user.strip() or "user"
    try:
        return name, path_in(users_dir(), name, ".json", what="user name")
    except ValueError as exc:
        raise SessionError(str(exc)) from None


def save_user(s) -> Path:
    cal = calibration_from_settings(s)
    name, path = user_file(s)
    path.write_text(json.dumps({"user": name, "calibration": cal.to_dict()}, indent=1))
    return path


def load_user(s) -> Path:
    name, path = user_file(s)
    if not path.is_file():
        raise SessionError(f"no saved calibration for user {name!r}")
    try:
        cal = Calibration.from_dict(json.loads(path.read_text())["calibration"])
    except (ValueError, KeyError, json.JSONDecodeError) as exc:
        raise SessionError(f"{path.name}: {exc}") from None
    calibration_to_settings(cal, s)
    if STATE.device is not None:  # the running session uses what the panel now shows
        STATE.device.calibration = calibration_from_settings(s)
    return path


# ----------------------------------------------------------------------------------------------------- device
def connect(context, port: str | None = None, baud: int | None = None) -> Device:
    """Open the device (or start the emulator) and its background reader; returns at once."""
    if STATE.device is not None:
        raise SessionError(f"already connected to {STATE.device.port}")
    s = context.scene.armnet
    p = prefs(context)
    port = port or (p.port_name() if p else EMULATOR)
    baud = int(baud or (p.baud if p else 115200))
    from armnet.fastrak.reader import FastrakReader

    emulator = capture = None
    calibration = None
    if port == EMULATOR:
        emulator, capture, path = _start_emulator(s)
        full = capture.calibration  # every part; only those of the station map are on the wire
        wire = emulated_stations(s)
        calibration = Calibration(full.measurements, {k: part for part, k in wire.items()},
                                  {k: v for k, v in full.offsets.items() if k in wire}, full.torso_correction)
        calibration_to_settings(calibration, s)
        reader_port, reset_wait = path, 0.5
    else:
        _check_port_free(port)
        reader_port, reset_wait = port, 10.0
    # station 1 also reports its stylus switch (item 16): a stylus there grasps (tasks.TaskRuntime._button)
    reader = FastrakReader(reader_port, baud=baud, units="inches", reset_wait_s=reset_wait, watchdog_s=2.0,
                           retry_delay_s=0.3, stylus_stations=(1,))
    dev = Device(port=port if port != EMULATOR else f"Emulator ({reader_port})", reader=reader, units="inches",
                 calibration=calibration, emulator=emulator, capture=capture)
    dev.connect_timeout_s = CONNECT_TIMEOUT_S if emulator is not None else CONNECT_TIMEOUT_DEVICE_S
    if capture is not None:
        # The emulated subject's rest (armnet.motion: torso upright at torso_rest_origin, facing world +Z, the
        # world's axes) in the transmitter frame: what a sit-upright initialisation would have taken.
        from armnet.motion import torso_rest_origin

        tx = capture.transmitter
        rest = torso_rest_origin(calibration.measurements)
        dev.anchor = Poses((tx.rot[0].T @ (rest - tx.pos[0]))[None], tx.rot[0].T[None])
    STATE.device = dev
    STATE.last_error = ""
    notify("INFO", f"Connecting to {dev.port} at {baud} baud")
    ensure_timer()
    return dev


def _check_port_free(port: str) -> None:
    import serial

    try:
        ser = serial.Serial(port, 9600, timeout=0, exclusive=True)
    except serial.SerialException as exc:
        msg = str(exc)
        if "busy" in msg.lower() or "resource temporarily unavailable" in msg.lower() or "lock" in msg.lower():
            raise SessionError(f"port {port} is busy (another program has it open)") from None
        raise SessionError(f"cannot open {port}: {msg}") from None
    ser.close()


def emulated_stations(s) -> dict[str, int]:
    """part -> station (1..4) of the settings' station map, for the emulator; SessionError if it is unusable."""
    wire = {part: int(getattr(s, f"station_{part}")) for part in STATION_PARTS if getattr(s, f"station_{part}") > 0}
    if sorted(wire.values()) != list(range(1, len(wire) + 1)) or "torso" not in wire:
        raise SessionError(f"station map {wire}: the emulator needs a torso and stations numbered 1..N once each")
    return wire


def _start_emulator(s):
    from armnet.fastrak.emulator import Emulator
    from armnet.fastrak.faults import parse_faults
    from armnet.motion import stylus_held, task_motion
    from armnet.poses import SensorTrack
    from armnet.virtual_sensors import sensor_track

    user = measurements_from_settings(s)
    try:
        faults = parse_faults(s.emulator_faults)
    except ValueError as exc:
        raise SessionError(f"emulator faults: {exc}") from None
    motion = task_motion(s.emulator_task, user, seed=int(s.emulator_seed))
    cap = sensor_track(motion, parts=STATION_PARTS)
    # the station map decides what is on the wire: e.g. a training session's right upper arm on station 4,
    # emitted from the motion's ground truth with the same imperfections as the other sensors
    by_part = {part: k for k, part in cap.calibration.stations.items()}
    live = {k: cap.track.stations[by_part[part]] for part, k in emulated_stations(s).items()}
    # the emulated subject holds the stylus switch (station 1, item 16) while carrying a cylinder
    buttons = {1: stylus_held(motion, cap.track.t)}
    # a pty where the OS has one (what third-party hosts open), else the in-process fastrak:// URL (Windows)
    emu = Emulator(SensorTrack(cap.track.t, live, buttons), busy_s=0.5, faults=faults, seed=int(s.emulator_seed),
                   transport="auto")
    path = emu.start()
    return emu, cap, path


def disconnect(reason: str = "") -> None:
    """Stop live and recording, close the reader and the emulator. Never raises."""
    stop_live()
    stop_recording()
    dev = STATE.device
    STATE.device = None
    if dev is not None:
        try:
            dev.reader.close()
        except Exception:
            pass
        if dev.emulator is not None:
            try:
                dev.emulator.stop()
            except Exception:
                pass
        if reason:
            notify("ERROR" if reason.startswith("!") else "INFO", reason.lstrip("!"))
        else:
            notify("INFO", f"Disconnected from {dev.port}")


def device_stats() -> dict:
    dev = STATE.device
    if dev is None:
        return {}
    st = dev.reader.stats
    return {"connected": st.connected, "rate_hz": st.rate_hz, "frames": st.frames, "records": st.records,
            "damaged": st.damaged, "dropped": st.dropped, "reconnects": st.reconnects, "last_error": st.last_error,
            "stations": st.stations}


# ------------------------------------------------------------------------------------------------------ model
def load_model(path: str | None):
    """(predictor, label) for a model path ('' or None: the preferences' default, else the shipped model)."""
    from armnet.model import HeuristicPredictor, ModelFileError, default_model_path, load_predictor

    if not path:
        p = prefs()
        path = bpy.path.abspath(p.default_model) if p and p.default_model else None
    elif path != "heuristic":  # armnet.model's name for its no-network fallback
        path = bpy.path.abspath(path)
    try:
        if path is None and not default_model_path().exists():
            return HeuristicPredictor(), "heuristic (no shipped model)"
        pred = load_predictor(path)
    except ModelFileError as exc:
        raise SessionError(f"model rejected: {exc}") from None
    except (OSError, ValueError) as exc:
        raise SessionError(f"model {path}: {exc}") from None
    label = getattr(pred, "name", "model")
    return pred, label


def model_info(path: str | None) -> dict:
    """The declared specification and training summary of a model file, cached by path and mtime."""
    from armnet.model import ModelFileError, default_model_path, read_metadata

    if path == "heuristic":
        return {"path": path, "name": "heuristic", "spec": "none (no network)", "features": "hand pose",
                "training": {"note": "armnet's rule-based fallback, weaker than the shipped network"}, "errors": {}}
    p = bpy.path.abspath(path) if path else None
    if not p:
        pr = prefs()
        p = bpy.path.abspath(pr.default_model) if pr and pr.default_model else str(default_model_path())
    try:
        key = (p, Path(p).stat().st_mtime)
    except OSError:
        return {"path": p, "error": "no such file"}
    if key in STATE.model_cache:
        return STATE.model_cache[key]
    try:
        meta = read_metadata(p)
        info = {"path": p, "spec": f"{meta['arm_spec']['name']} v{meta['arm_spec']['version']}",
                "features": f"{meta['features']['name']} v{meta['features']['version']}",
                "training": meta.get("training", {}), "errors": meta.get("errors", {}),
                "name": meta.get("name", Path(p).stem)}
    except ModelFileError as exc:
        info = {"path": p, "error": str(exc)}
    STATE.model_cache[key] = info
    return info


# ------------------------------------------------------------------------------------------------------- live
def build_solver(settings, measurements: Measurements):
    arm = rigmod.check_armature(settings)
    mapping = rigmod.mapping_from_settings(settings)
    geom = rigmod.geometry(arm)
    try:
        solver = RigSolver(geom, mapping, measurements)
    except RigError as exc:
        raise SessionError(f"rig {arm.name}: {exc}") from None
    return arm, solver


def ensure_anchor(dev: Device) -> Poses | None:
    """The stage frame: set at connect (emulator), at the sit-upright initialisation, else from the newest frame."""
    if dev.anchor is None and dev.calibration is not None:
        frame = dev.reader.latest_frame()
        if frame is not None:
            parts = part_poses(frame_poses(frame, dev.units), dev.calibration)
            if "torso" in parts:
                dev.anchor = stage_anchor(parts["torso"])
    return dev.anchor


def start_live(context) -> Live:
    s = context.scene.armnet
    dev = STATE.device
    if dev is None:
        raise SessionError("connect the device first (Device panel)")
    if STATE.live is not None:
        return STATE.live
    cal = dev.calibration or calibration_from_settings(s)
    dev.calibration = cal
    predictor, label = load_model(s.model_path)
    predictor.reset()
    arm, solver = build_solver(s, cal.measurements)
    if s.rig_scaling == 'USER':
        k = 1.0 / solver.motion_scale
        arm.scale = (k, k, k)
    try:
        writer = rigmod.PoseWriter(arm, [solver.geometry.names[b] for b in solver.driven_bones],
                                   solver.mapping["root"])
    except RigError as exc:
        raise SessionError(str(exc)) from None
    camera = s.head_camera if (s.drive_camera and s.head_camera is not None) else None
    rigmod.apply_switches(arm)   # e.g. a generated Rigify rig's IK/FK switches to FK
    context.view_layer.update()
    passive_state = rigmod.PassiveState(arm, solver)
    STATE.live = Live(predictor, label, solver, writer, arm, camera, anchor=ensure_anchor(dev),
                      armature_name=arm.name, camera_name=camera.name if camera is not None else "",
                      passive_state=passive_state, passive=passive_state.read(arm))
    STATE.live.worker = SolveThread(dev, STATE.live)
    STATE.live.worker.start()
    notify("INFO", f"Live on {arm.name} with {label}")
    if solver.warnings:   # an implausible rest pose: the anatomical frames may be off
        notify("WARNING", f"rig {arm.name}: {'; '.join(solver.warnings)}")
    ensure_timer()
    return STATE.live


def stop_live(reason: str = "") -> None:
    live = STATE.live
    STATE.live = None
    if live is not None and live.worker is not None:
        live.worker.stop()
    if live is not None and reason:
        notify("ERROR" if reason.startswith("!") else "INFO", reason.lstrip("!"))


def swap_model(path: str) -> str:
    """Load another model into the running session; on failure keep the old one and raise SessionError."""
    predictor, label = load_model(path)
    if STATE.live is not None:
        predictor.reset()
        STATE.live.predictor, STATE.live.model_label = predictor, label
    return label


# -------------------------------------------------------------------------------------------------- recording
def takes_dir(context=None) -> Path:
    from . import user_data

    return user_data.folder("takes", context)


def start_recording(context) -> Recording:
    from armnet.takes import TakeError, TakeLabels, TakeWriter

    dev = STATE.device
    if dev is None:
        raise SessionError("connect the device first (Device panel)")
    if STATE.recording is not None:
        return STATE.recording
    s = context.scene.armnet
    cal = dev.calibration or calibration_from_settings(s)
    dev.calibration = cal
    try:
        labels = TakeLabels(s.take_user.strip() or s.user.strip() or "U", s.take_task, int(s.take_run),
                            int(s.take_session))
    except TakeError as exc:  # names typed in the panel are data: a bad one is the user's to fix
        raise SessionError(str(exc)) from None
    folder = takes_dir(context)
    path = folder / f"{labels.name}.take"
    while path.exists():
        labels.run += 1
        path = folder / f"{labels.name}.take"
    s.take_run = labels.run
    anchor = ensure_anchor(dev)
    setup = dev.reader.setup
    output = {int(k): list(v) for k, v in setup.items.items()} if setup else [2, 11, 1]
    stations = {k: v for k, v in cal.stations.items() if setup is None or k in setup.stations} or cal.stations
    try:
        writer = TakeWriter(path, labels=labels, stations=stations, units=TAKE_UNITS.get(dev.units, "in"),
                            output_list=output, calibration=cal, source=f"blender:{dev.port}",
                            extra={"blender": bpy.app.version_string, "task_scene": s.take_task},
                            stage_anchor=anchor)
    except (TakeError, OSError) as exc:
        raise SessionError(f"cannot start take {path.name}: {exc}") from None
    with STATE.rec_lock:
        if STATE.live is None:
            dev.reader.drain_records()  # the take starts now (while live, the solver thread drains)
        STATE.recording = Recording(writer, path)
    s.last_take = str(path)
    notify("INFO", f"Recording {path.name}")
    return STATE.recording


def stop_recording() -> Path | None:
    with STATE.rec_lock:
        rec = STATE.recording
        STATE.recording = None
    if rec is None:
        return None
    dev = STATE.device
    try:
        if dev is not None and STATE.live is None:
            rest = dev.reader.drain_records()
            if rest:
                rec.append(rest)
    except Exception:
        pass
    try:
        rec.writer.close()
    except Exception as exc:
        notify("ERROR", f"closing take {rec.path.name}: {exc}")
    else:
        notify("INFO", f"Take {rec.path.name} saved ({rec.rows} records)")
    return rec.path


class SolveThread(threading.Thread):
    """While live: drains every record from the reader (appending them to the take when recording), groups them
    into complete frames exactly as the reader does, and solves EVERY frame through armnet's vectorised path
    for one frame (:func:`armnet.rig_pose.solve_body`, the bake's path for N frames), so a temporal network
    sees all frames whatever the UI's rate. Touches no Blender data; the main thread's
    live_tick only writes the newest result onto the bones. A failure is kept in ``error`` for live_tick."""

    def __init__(self, dev: Device, live: Live):
        super().__init__(name="armnet-solve", daemon=True)
        self.dev, self.live = dev, live
        self.stop_event = threading.Event()
        self.latest = None          # (seq, frame, result, device time s, device sample index)
        self.seq = 0
        self.error: BaseException | None = None
        self.solve_ms: list = []
        setup = dev.reader.setup
        self.stations = tuple(sorted(setup.stations)) if setup else tuple(sorted(dev.calibration.stations))
        from armnet.device_clock import LiveClock

        self.clock = LiveClock(self.stations)  # each record's sample index and device time, causally

    def run(self) -> None:
        from armnet.fastrak.frames import FrameAssembler

        frames = FrameAssembler(self.stations)
        switch = sys.getswitchinterval()
        # the solver holds the GIL for most of a frame: hand it to Blender's main thread within 0.5 ms, not 5 ms
        sys.setswitchinterval(min(switch, GIL_SWITCH_S))
        try:
            ready = getattr(self.dev.reader, "records_ready", None)
            while not self.stop_event.is_set():
                if ready is not None:  # event-driven: woken by the reader as records arrive
                    ready.wait(0.05)
                    ready.clear()
                records = self.dev.reader.drain_records()
                if not records:
                    if ready is None:
                        self.stop_event.wait(0.002)
                    continue
                with STATE.rec_lock:
                    rec = STATE.recording
                    if rec is not None:
                        rec.append(records)
                index, device_s = self.clock.add([r.station for r in records], [r.arrival_s for r in records])
                for r, k, t in zip(records, index.tolist(), device_s.tolist()):
                    done = frames.add(r)
                    if done is not None:
                        self._solve(done, t, k)
        except BaseException as exc:  # reported by live_tick on the main thread
            self.error = exc
        finally:
            sys.setswitchinterval(switch)

    def _solve(self, frame, t: float, index: int) -> None:
        t0 = time.perf_counter()
        body = solve_frame(self.dev, self.live, frame, t)
        self.seq += 1
        self.latest = (self.seq, frame, body, t, index)
        self.solve_ms.append((time.perf_counter() - t0) * 1e3)
        if len(self.solve_ms) > 2000:
            del self.solve_ms[:1000]

    def stop(self) -> None:
        self.stop_event.set()
        ready = getattr(self.dev.reader, "records_ready", None)
        if ready is not None:
            ready.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(2.0)


# ------------------------------------------------------------------------------------------------------- tick
def live_tick(context=None) -> bool:
    """One step on the main thread: drain records (to the take), apply the newest frame. True if a frame was
    applied. Ends the session with a status message on any failure; never raises."""
    context = context or bpy.context
    dev = STATE.device
    if dev is None:
        return False
    t0 = time.perf_counter()
    try:
        live = STATE.live
        if live is None:  # no solver thread: the records are ours
            records = dev.reader.drain_records()
            with STATE.rec_lock:
                rec = STATE.recording
                if rec is not None and records:
                    rec.append(records)
        elif live.worker is not None and live.worker.error is not None:
            raise live.worker.error
        now = time.monotonic()
        frame = dev.reader.latest_frame()
        stats = dev.reader.stats
        if stats.damaged > dev.damaged_reported:
            dev.damaged_reported = stats.damaged
            notify("WARNING", f"{stats.damaged} damaged bytes/records from {dev.port} skipped; stream resynced")
        if frame is not None and frame is not dev.last_frame:
            dev.last_frame, dev.last_frame_at = frame, now
            dev.frames_seen += 1
        else:
            since = now - (dev.last_frame_at or dev.started)
            limit = LOST_TIMEOUT_S if dev.frames_seen else dev.connect_timeout_s
            if since > limit:
                what = "stopped answering" if dev.frames_seen else "is not answering"
                err = f": {stats.last_error}" if stats.last_error else ""
                taken = ""
                if STATE.recording is not None:
                    taken = f"; take {STATE.recording.path.name} kept ({STATE.recording.rows} records)"
                disconnect(f"!Device {dev.port} {what} (no frame for {since:.1f} s){err}{taken}")
                return False
        if live is None:
            return False
        gone = "" if rig_alive(live) else f"armature {live.armature_name} was deleted"
        gone = gone or rig_gone(live)
        if gone:
            stop_live(f"!Live stopped: {gone}")
            return False
        live.passive = live.passive_state.read(live.armature)
        latest = live.worker.latest if live.worker is not None else None
        if latest is None or latest[0] == live.applied_seq:
            return False
        live.applied_seq = latest[0]
        _write_result(live, latest[1], latest[2], latest[3], latest[4])
        live.frames_applied += 1
        live.tick_ms.append((time.perf_counter() - t0) * 1e3)
        if len(live.tick_ms) > 2000:
            del live.tick_ms[:1000]
        return True
    except Exception as exc:  # never into Blender: end the session with the reason
        detail = f"{type(exc).__name__}: {exc}"
        print(traceback.format_exc())
        kept = ""
        if STATE.recording is not None:
            kept = f"; take {STATE.recording.path.name} kept"
        stop_live()
        stop_recording()
        notify("ERROR", f"Live stopped: {detail}{kept}")
        return False


def frame_poses(frame, units: str) -> dict[int, Poses]:
    """A complete frame (station -> Record) as one pose per station, metres."""
    from armnet.fastrak.sensor_poses import records_to_poses

    return records_to_poses([frame[k] for k in sorted(frame)], units)


def solve_frame(dev: Device, live: Live, frame, t: float | None = None) -> BodySolve:
    """One complete frame through armnet's path (:func:`armnet.rig_pose.solve_body`, N=1); the first frame
    without a stage anchor sets it. ``t``: the frame's device time (the solver thread's device clock; default its
    last record's arrival)."""
    if t is None:
        t = frame[max(frame)].arrival_s
    try:
        body = solve_body(live.solver, frame_poses(frame, dev.units), dev.calibration, live.predictor,
                          anchor=live.anchor or dev.anchor, t=np.array([t], float), passive=live.passive)
    except ValueError as exc:
        raise SessionError(str(exc)) from None
    if live.anchor is None:
        live.anchor = dev.anchor = dev.anchor or body.anchor
    return body


def rig_gone(live: Live) -> str:
    """Why the live armature can no longer be driven ('' while it can): deleted, renamed or unlinked."""
    try:
        name = live.armature.name
    except ReferenceError:
        return f"armature {live.armature_name} was deleted"
    if name != live.armature_name:
        return f"armature {live.armature_name} was renamed to {name}; start live again"
    if bpy.data.objects.get(name) != live.armature or not live.armature.users_scene:
        return f"armature {name} was deleted"
    return ""


def _apply_frame(context, dev: Device, live: Live, frame) -> None:
    """One frame solved and written onto the rig synchronously (benchmarks; live uses the solver thread)."""
    _write_result(live, frame, solve_frame(dev, live, frame), frame[max(frame)].arrival_s)


def _write_result(live: Live, frame, body: BodySolve, t: float, index: int | None = None) -> None:
    """A solved frame onto the rig (main thread): bone writes, head camera, task-scene contacts. ``t``: the
    frame's device time (s), ``index`` its device sample index."""
    rp = body.rig
    live.writer.write(rp.quats[0], rp.root_location[0])
    live.last = {"t": float(t), "index": index, "arrival_s": float(frame[max(frame)].arrival_s),
                 "frame": frame, "solve": body, "quats": rp.quats[0],
                 "root_location": rp.root_location[0], "bones": live.writer.names}
    if any(p in body.torso_frame for p in UPPER_ARMS):  # a training session: the network vs the worn sensor
        from armnet.arms import upper_arm_elbow_errors

        dev = STATE.device
        if dev is not None and dev.calibration is not None:
            for side, d in upper_arm_elbow_errors(body.torso_frame, body.arms, dev.calibration.measurements).items():
                errs = live.elbow_error_cm.setdefault(side, [])
                errs.append(float(d[0]) * 100.0)
                del errs[:-300]  # the last ~10 s
    if live.camera is not None:
        _place_camera(live, rp)
    if STATE.task_runtime is not None:
        STATE.task_runtime.update(live, rp)


def frame_detail(live: Live, predictor=None) -> dict:
    """The newest frame solved again (solve_frame) with ``predictor`` (default: a fresh one of the session's
    model), e.g. a stateless one to compare with: a :class:`armnet.rig_pose.BodySolve`."""
    dev = STATE.device
    if predictor is None:
        predictor, _ = load_model(bpy.context.scene.armnet.model_path)
    probe = Live(predictor, "", live.solver, live.writer, live.armature, None, anchor=live.anchor,
                 passive=live.passive)
    return solve_frame(dev, probe, live.last["frame"], live.last["t"])


def _place_camera(live: Live, rp) -> None:
    from mathutils import Matrix

    a_head = rp.frames["head"][0]   # the head's anatomical frame, armature space
    cam = np.eye(4)
    cam[:3, :3] = a_head @ np.diag([-1.0, 1.0, -1.0])   # camera: X right, Y up, looking down -Z
    head = rp.matrix(live.solver.mapping["head"])[0, :3, 3]   # the head bone's head as posed
    eye = head + a_head @ np.array([0.0, 0.08, 0.08]) * live.solver.motion_scale
    cam[:3, 3] = eye
    live.camera.matrix_world = live.armature.matrix_world @ Matrix(cam.tolist())


# ------------------------------------------------------------------------------------------------------ timer
TIMER_INTERVAL_S = 1.0 / 120.0


def _timer_fn():
    if STATE.device is None:
        STATE.timer_running = False
        return None
    live_tick(bpy.context)
    return TIMER_INTERVAL_S


def ensure_timer() -> None:
    """Drive ``live_tick`` from bpy.app.timers while a device is connected (the modal operator also calls it;
    a tick only applies frames it has not applied yet)."""
    if not bpy.app.timers.is_registered(_timer_fn):
        bpy.app.timers.register(_timer_fn, first_interval=TIMER_INTERVAL_S, persistent=True)
    STATE.timer_running = True


def rig_alive(live: Live) -> bool:
    """False once the live armature was deleted: removed from the file (its Python object then raises
    ReferenceError) or from every scene (Delete in the viewport)."""
    try:
        return live.armature.type == 'ARMATURE' and bool(live.armature.users_scene)
    except ReferenceError:
        return False


def rebind_after_undo() -> None:
    """Undo/redo replace Blender's data: the session takes its calibration from the scene again (what the
    panel shows), and finds the live armature and camera again by name (or stops live)."""
    dev = STATE.device
    if dev is not None:
        try:
            dev.calibration = calibration_from_settings(bpy.context.scene.armnet)
        except Exception as exc:  # an invalid restored calibration: keep the session's, say so
            notify("WARNING", f"calibration after undo not used: {exc}")
    live = STATE.live
    if live is None:
        return
    try:
        name = live.armature_name
        arm = bpy.data.objects.get(name)
        if arm is None or arm.type != 'ARMATURE':
            stop_live(f"!Live stopped: armature {name} is gone")
            return
        live.armature = arm
        live.writer = rigmod.PoseWriter(arm, [live.solver.geometry.names[b] for b in live.solver.driven_bones],
                                        live.solver.mapping["root"])
        live.passive_state = rigmod.PassiveState(arm, live.solver)
        if live.camera_name:
            live.camera = bpy.data.objects.get(live.camera_name)
    except Exception as exc:
        stop_live(f"!Live stopped after undo: {exc}")


def shutdown(reason: str = "") -> None:
    """Everything off (file load, add-on disable). Never raises."""
    try:
        disconnect(reason)
    except Exception:
        pass
    try:
        if bpy.app.timers.is_registered(_timer_fn):
            bpy.app.timers.unregister(_timer_fn)
    except Exception:
        pass
    STATE.timer_running = False
    STATE.task_runtime = None


def ground_truth_elbows(dev: Device, body: BodySolve) -> dict[str, np.ndarray] | None:
    """Emulator only: the elbows (torso frame) of the emulated upper-arm sensors at the frame nearest in the
    track to the frame just solved (matched on the live sensors' positions)."""
    cap = dev.capture
    if cap is None:
        return None
    tr = cap.track
    parts = body.parts
    key = []
    ref = []
    for station, part in DEFAULT_STATIONS.items():
        if part in parts and station in tr.stations:
            cal = cap.calibration
            key.append(part_poses({station: tr.stations[station]}, cal)[part].pos)
            ref.append(parts[part].pos[0])
    if not key:
        return None
    d = sum(np.sum((k - r) ** 2, axis=1) for k, r in zip(key, ref))
    i = int(np.argmin(d))
    sensors = {s: tr.stations[s][i:i + 1] for s in tr.stations}
    tf = torso_frame(part_poses(sensors, cap.calibration))
    return sensor_elbows(tf, cap.calibration.measurements)
