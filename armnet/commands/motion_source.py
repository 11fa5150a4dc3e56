"""Motion for the emulator: a take, a BVH file (through virtual sensors) or a procedural thesis task, as a
SensorTrack of stations 1..4 in the transmitter frame (metres)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armnet.fastrak.codec import Record
from armnet.fastrak.sensor_poses import records_to_poses
from armnet.motion import MOTIONS
from armnet.motion import TASKS as TASKS  # re-exported: the thesis tasks a --motion may name
from armnet.poses import Poses, SensorTrack

#: the sensors a FASTRAK carries in live use, station -> body part (armnet.virtual_sensors.DEFAULT_STATIONS)
LIVE_PARTS = ("torso", "head", "right_hand", "left_hand")


def check_parts(parts) -> tuple[str, ...]:
    """Body parts of stations 1..N (at most 4, each once, names from ``armnet.body.PARTS``), e.g. a training
    session's ``torso,head,right_hand,right_upper_arm``; ValueError naming a bad one."""
    from armnet.body import PARTS

    parts = tuple(p.strip() for p in (parts.split(",") if isinstance(parts, str) else parts))
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts or len(parts) > 4 or len(set(parts)) != len(parts):
        raise ValueError(f"parts {','.join(parts)!r}: expected up to four different body parts of "
                         f"{', '.join(PARTS)} (station 1 first)")
    return parts


def load_motion(spec: str | None, *, seed: int = 0, duration_s: float | None = None,
                parts=LIVE_PARTS) -> SensorTrack:
    """``spec``: a ``.take`` directory, a ``.bvh`` file, a task name (``rand``/``rot``/``highrot``, user B),
    ``wrist_pivot`` (the right hand's wrist pivot, :func:`armnet.motion.wrist_pivot_motion`, 8 s looped), or
    None for ``rand``. ``parts`` are the body parts on stations 1..4 (default :data:`LIVE_PARTS`; a training
    session puts an upper arm on one, e.g. ``right_upper_arm``: virtual sensors emit it from the motion's ground
    truth with the same imperfections as the others). A take keeps its own stations 1..4 when ``parts`` is the
    default, else its stations are picked by part. A task's station 1 reports the stylus held during each grasp
    (:func:`armnet.motion.stylus_held`, never in ``rand``)."""
    parts = check_parts(parts)
    if spec is None or spec in MOTIONS:
        return _task_track(spec or "rand", seed, duration_s, parts)
    path = Path(spec)
    if path.suffix == ".bvh":
        from armnet.mocap import load_bvh_body_motion
        from armnet.virtual_sensors import sensor_track

        return sensor_track(load_bvh_body_motion(path), parts=parts, seed=seed,
                            stations={i + 1: p for i, p in enumerate(parts)}).track
    if path.is_dir():
        from armnet.takes import open_take

        take = open_take(path, on_corrupt="skip")
        track = track_from_records(take.to_records(), take.units)
        if parts == LIVE_PARTS:
            return _first_four(track)
        by_part = {p: s for s, p in take.stations.items()}
        missing = [p for p in parts if by_part.get(p) not in track.stations]
        if missing:
            raise ValueError(f"{path}: the take has no station for {', '.join(missing)}")
        return SensorTrack(track.t, {i + 1: track.stations[by_part[p]] for i, p in enumerate(parts)},
                           {i + 1: track.buttons[by_part[p]] for i, p in enumerate(parts)
                            if by_part[p] in track.buttons})
    raise ValueError(f"--motion {spec!r}: expected a .take directory, a .bvh file or one of "
                     f"{', '.join(MOTIONS)}")


def _task_track(task: str, seed: int, duration_s: float | None, parts=LIVE_PARTS) -> SensorTrack:
    from armnet.body import THESIS_USERS
    from armnet.motion import stylus_held, subject_motion
    from armnet.virtual_sensors import sensor_track

    motion = subject_motion(task, THESIS_USERS["B"], seed=seed, duration_s=duration_s)
    track = sensor_track(motion, parts=parts, seed=seed, stations={i + 1: p for i, p in enumerate(parts)}).track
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
