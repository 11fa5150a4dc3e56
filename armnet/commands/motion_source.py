"""Motion for the emulator: a take, a BVH file (through virtual sensors) or a procedural thesis task, as a
SensorTrack of stations 1..4 in the transmitter frame (metres)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armnet.poses import Poses, SensorTrack

from armnet.fastrak.codec import Record
from armnet.fastrak.sensor_poses import records_to_poses

#: the sensors a FASTRAK carries in live use, station -> body part (armnet.virtual_sensors.DEFAULT_STATIONS)
LIVE_PARTS = ("torso", "head", "right_hand", "left_hand")
TASKS = ("rand", "rot", "highrot")


def load_motion(spec: str | None, *, seed: int = 0, duration_s: float | None = None) -> SensorTrack:
    """``spec``: a ``.take`` directory, a ``.bvh`` file, a task name (``rand``/``rot``/``highrot``, user B), or
    None for ``rand``. Stations beyond 4 (ground-truth upper arms) are left out. A task's station 1 reports the
    stylus held during each grasp (:func:`armnet.motion.stylus_held`, never in ``rand``)."""
    if spec is None or spec in TASKS:
        return _task_track(spec or "rand", seed, duration_s)
    path = Path(spec)
    if path.suffix == ".bvh":
        from armnet.mocap import load_bvh_body_motion
        from armnet.virtual_sensors import sensor_track

        return _first_four(sensor_track(load_bvh_body_motion(path), parts=LIVE_PARTS, seed=seed).track)
    if path.is_dir():
        from armnet.takes import open_take

        take = open_take(path, on_corrupt="skip")
        return _first_four(track_from_records(take.to_records(), take.units))
    raise ValueError(f"--motion {spec!r}: expected a .take directory, a .bvh file or one of {', '.join(TASKS)}")


def _task_track(task: str, seed: int, duration_s: float | None) -> SensorTrack:
    from armnet.body import THESIS_USERS
    from armnet.motion import task_motion
    from armnet.virtual_sensors import sensor_track

    from armnet.motion import stylus_held

    motion = task_motion(task, THESIS_USERS["B"], seed=seed, duration_s=duration_s)
    track = sensor_track(motion, parts=LIVE_PARTS, seed=seed).track
    # the subject holds the stylus switch (station 1, item 16) while carrying a cylinder, as in the add-on
    return SensorTrack(track.t, track.stations, {1: stylus_held(motion, track.t)})


def _first_four(track: SensorTrack) -> SensorTrack:
    stations = {s: p for s, p in track.stations.items() if 1 <= s <= 4}
    if not stations:
        raise ValueError("the motion has no FASTRAK stations 1..4")
    return SensorTrack(track.t, stations, {s: b for s, b in track.buttons.items() if s in stations})


def track_from_records(records: list[Record], units: str) -> SensorTrack:
    """Recorded records -> a SensorTrack on the first station's arrival times (other stations: their latest
    sample at or before each time; button from item 16 where recorded)."""
    by_station: dict[int, list[Record]] = {}
    for r in records:
        by_station.setdefault(r.station, []).append(r)
    if not by_station:
        raise ValueError("no records to build a motion from")
    first = min(by_station)
    t = np.array([r.arrival_s for r in by_station[first]], float)
    if not np.all(np.isfinite(t)):
        t = np.arange(len(t)) * len(by_station) / 120.0
    t = t - t[0]
    stations, buttons = {}, {}
    t0 = by_station[first][0].arrival_s
    for s, recs in by_station.items():
        poses = records_to_poses(recs, units)[s]
        ts = np.array([r.arrival_s for r in recs], float) - t0
        idx = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(recs) - 1) if np.all(np.isfinite(ts)) \
            else np.minimum(np.arange(len(t)), len(recs) - 1)
        stations[s] = Poses(poses.pos[idx], poses.rot[idx])
        if all(16 in r.values for r in recs):
            buttons[s] = np.array([int(recs[i].values[16][0]) for i in idx])
    return SensorTrack(t, stations, buttons)
