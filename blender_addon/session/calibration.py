"""Calibration: the settings (the Calibrate panel) to and from :class:`armnet.body.Calibration`, the sit-upright
initialisation, the stage anchor, and the users' saved calibrations.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from armnet.body import Calibration, Measurements, SensorOffset, part_poses, upright_correction
from armnet.names import path_in
from armnet.poses import Poses
from armnet.rig_pose import stage_anchor

from .state import STATE, STATION_PARTS, Device, SessionError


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


def frame_poses(frame, units: str) -> dict[int, Poses]:
    """A complete frame (station -> Record) as one pose per station, metres."""
    from armnet.fastrak.sensor_poses import records_to_poses

    return records_to_poses([frame[k] for k in sorted(frame)], units)


def ensure_anchor(dev: Device) -> Poses | None:
    """The stage frame: set at connect (emulator), at the sit-upright initialisation, else from the newest frame."""
    if dev.anchor is None and dev.calibration is not None:
        frame = dev.reader.latest_frame()
        if frame is not None:
            parts = part_poses(frame_poses(frame, dev.units), dev.calibration)
            if "torso" in parts:
                dev.anchor = stage_anchor(parts["torso"])
    return dev.anchor


def users_dir() -> Path:
    from .. import user_data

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


def wrist_pivot_from_take(s, side: str, take_path) -> tuple[str, object]:
    """The hand sensor's offset to the wrist from a wrist-pivot take (``armnet.wrist_pivot``: the forearm resting,
    the hand waving about the wrist), written into the scene's offset for ``side``'s hand and into the running
    session. Returns (part, the fit)."""
    from armnet.takes import TakeError, open_take
    from armnet.wrist_pivot import PivotError, fit_pivot, offset_from_pivot

    part = f"{side}_hand"
    if not take_path:
        raise SessionError("wrist pivot: record a pivot take first (Record, e.g. Stop after 8 s)")
    try:
        take = open_take(take_path)
        station = next((k for k, p in take.stations.items() if p == part), None)
        if station is None:
            raise SessionError(f"wrist pivot: take {take.name} has no {part} station")
        _, poses = take.station_poses(station)
        fit = fit_pivot(poses, what=f"take {take.name} station {station} ({part})")
    except (TakeError, PivotError) as exc:
        raise SessionError(str(exc)) from None
    cal = offset_from_pivot(calibration_from_settings(s), part, fit)
    setattr(s, f"offset_{part}", tuple(float(x) for x in cal.offset(part).offset_m))
    if STATE.device is not None:  # the running session uses what the panel now shows
        STATE.device.calibration = calibration_from_settings(s)
    return part, fit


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
