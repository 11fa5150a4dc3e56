"""Recording: the take the device's records are appended to (by the solver thread while live, else by the tick).
"""

from __future__ import annotations

from pathlib import Path

import bpy

from .calibration import calibration_from_settings, ensure_anchor
from .state import STATE, TAKE_UNITS, Recording, SessionError, notify


def takes_dir(context=None) -> Path:
    from .. import user_data

    return user_data.folder("takes", context)


def start_recording(context) -> Recording:
    from armnet.takes import RecordWindow, TakeError, TakeLabels, TakeWriter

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
        STATE.recording = Recording(writer, path, window=RecordWindow(float(s.record_seconds) or None))
    s.last_take = str(path)
    notify("INFO", f"Recording {path.name}" + (f" for {s.record_seconds:g} s" if s.record_seconds else ""))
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
