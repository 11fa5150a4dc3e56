"""Live: the model, the rig solver and the solver thread that solves every complete frame through armnet
(:func:`armnet.spine.solve_frame_records`: :func:`armnet.rig_pose.solve_body` for N=1), and the main thread's
writes of the newest solve onto the rig.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import bpy
import numpy as np

from armnet.body import Measurements
from armnet.rig_pose import BodySolve, RigError, RigSolver
from armnet.spine import solve_frame_records

from .. import rig as rigmod
from .calibration import calibration_from_settings, ensure_anchor
from .state import GIL_SWITCH_S, STATE, UPPER_ARMS, Device, Live, SessionError, notify, prefs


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


def build_solver(settings, measurements: Measurements):
    arm = rigmod.check_armature(settings)
    mapping = rigmod.mapping_from_settings(settings)
    geom = rigmod.geometry(arm)
    try:
        solver = RigSolver(geom, mapping, measurements)
    except RigError as exc:
        raise SessionError(f"rig {arm.name}: {exc}") from None
    return arm, solver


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
    from .device import ensure_timer  # (device imports this module: its tick drives live)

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


class SolveThread(threading.Thread):
    """While live: drains every record from the reader (appending them to the take when recording), groups them
    into complete frames exactly as the reader does, and solves EVERY frame through armnet's one-frame path
    (:func:`solve_frame`: the bake's :func:`armnet.rig_pose.solve_body` row, in plain floats), so a temporal network
    sees all frames whatever the UI's rate. Touches no Blender data; the main thread's
    live_tick only writes the newest result onto the bones. A failure is kept in ``error`` for live_tick."""

    def __init__(self, dev: Device, live: Live):
        super().__init__(name="armnet-solve", daemon=True)
        self.dev, self.live = dev, live
        self.stop_event = threading.Event()
        # (seq, frame, result, device time s, device sample index, the in-between pose the solve read)
        self.latest = None
        self.seq = 0
        self.solved = threading.Event()  # set by every solve: a waiter (the tests' timer) wakes for the result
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
            reader = self.dev.reader
            ready = getattr(reader, "records_ready", None)
            add = frames.add
            while not self.stop_event.is_set():
                if ready is not None:  # event-driven: woken by the reader once per complete frame
                    ready.wait(0.05)
                    ready.clear()
                records = reader.drain_records()
                if not records:
                    if ready is None:
                        self.stop_event.wait(0.002)
                    continue
                with STATE.rec_lock:
                    rec = STATE.recording
                    if rec is not None:
                        rec.append(records)
                index, device_s = self.clock.add_records(records)
                for r, k, t in zip(records, index, device_s):
                    done = add(r)
                    if done is not None:
                        self._solve(done, t, k)
        except BaseException as exc:  # reported by live_tick on the main thread
            self.error = exc
        finally:
            sys.setswitchinterval(switch)

    def _solve(self, frame, t: float, index: int) -> None:
        t0 = time.perf_counter()
        passive = self.live.passive   # read before the solve: a newer one read by the tick meanwhile is solved again
        body = solve_frame(self.dev, self.live, frame, t)
        if wants_detail(self.dev, self.live):   # built here (armnet.small_body: on first read), not on the main thread
            body.rig.targets
        self.seq += 1
        self.latest = (self.seq, frame, body, t, index, passive)
        self.solved.set()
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


def solve_frame(dev: Device, live: Live, frame, t: float | None = None) -> BodySolve:
    """One complete frame through armnet's path (:func:`armnet.spine.solve_frame_records`: the bake's
    :func:`armnet.rig_pose.solve_body` for N=1, from the records on in plain floats); the first frame without a
    stage anchor sets it. ``t``: the frame's device time (the solver thread's device clock; default its last
    record's arrival)."""
    if t is None:
        t = frame[max(frame)].arrival_s
    try:
        body = solve_frame_records(live.solver, frame, dev.units, dev.calibration, live.predictor,
                                   anchor=live.anchor or dev.anchor, t=t, passive=live.passive)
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


def rig_alive(live: Live) -> bool:
    """False once the live armature was deleted: removed from the file (its Python object then raises
    ReferenceError) or from every scene (Delete in the viewport)."""
    try:
        return live.armature.type == 'ARMATURE' and bool(live.armature.users_scene)
    except ReferenceError:
        return False


def _apply_frame(context, dev: Device, live: Live, frame) -> None:
    """One frame solved and written onto the rig synchronously (benchmarks; live uses the solver thread)."""
    write_result(live, frame, solve_frame(dev, live, frame), frame[max(frame)].arrival_s)


def wants_detail(dev: Device, live: Live) -> bool:
    """Whether write_result reads a solve's arrays beyond the bone rotations (task-scene contacts, the head camera,
    a training session's elbow check against the upper-arm sensor)."""
    cal = dev.calibration
    return (STATE.task_runtime is not None or live.camera is not None
            or (cal is not None and any(p in cal.stations.values() for p in UPPER_ARMS)))


def write_result(live: Live, frame, body: BodySolve, t: float, index: int | None = None) -> None:
    """A solved frame onto the rig (main thread): bone writes, head camera, task-scene contacts. ``t``: the
    frame's device time (s), ``index`` its device sample index."""
    rp = body.rig
    live.writer.write(rp.quats[0], rp.root_location[0])
    live.last = {"t": float(t), "index": index, "arrival_s": float(frame[max(frame)].arrival_s),
                 "frame": frame, "solve": body, "quats": rp.quats[0],
                 "root_location": rp.root_location[0], "bones": live.writer.names}
    dev = STATE.device
    cal = dev.calibration if dev is not None else None
    # a training session (the network vs the worn sensor) decided by the station map (wants_detail)
    if cal is not None and any(p in cal.stations.values() for p in UPPER_ARMS):
        from armnet.arms import upper_arm_elbow_errors

        for side, d in upper_arm_elbow_errors(body.torso_frame, body.arms, cal.measurements).items():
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
