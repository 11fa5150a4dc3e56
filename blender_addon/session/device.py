"""The device (a FASTRAK or the built-in emulator) read on armnet's background thread, and ``live_tick`` which,
on Blender's main thread, drains the records (into the take when recording) and applies only the newest complete
frame to the rig, driven by a timer while connected. Nothing here blocks: every call into the reader returns at once.
"""

from __future__ import annotations

import time
import traceback

import bpy

from armnet.body import Calibration
from armnet.poses import Poses
from armnet.rig_pose import rig_on_passive

from .calibration import calibration_to_settings, measurements_from_settings
from .live import rig_alive, rig_gone, stop_live, write_result
from .recording import stop_recording
from .state import (CONNECT_TIMEOUT_DEVICE_S, CONNECT_TIMEOUT_S, EMULATOR, LOST_TIMEOUT_S, STATE,
                    STATION_PARTS, Device, SessionError, notify, prefs)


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
    from armnet.motion import stylus_held, subject_motion
    from armnet.poses import SensorTrack
    from armnet.virtual_sensors import sensor_track

    user = measurements_from_settings(s)
    try:
        faults = parse_faults(s.emulator_faults)
    except ValueError as exc:
        raise SessionError(f"emulator faults: {exc}") from None
    motion = subject_motion(s.emulator_task, user, seed=int(s.emulator_seed))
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
        if STATE.recording is not None and STATE.recording.full:  # its Stop-after seconds are in
            path = stop_recording()
            if path is not None:  # as the Stop operator: the take just recorded is the one to bake
                context.scene.armnet.bake_take = str(path)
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
        seq, solved, body, t, index, passive = latest
        live.applied_seq = seq
        if passive is not live.passive:   # solved before this tick read the in-between bones' new pose
            body = rig_on_passive(live.solver, body, live.passive)
        write_result(live, solved, body, t, index)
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
