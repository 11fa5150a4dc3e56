"""Device values <-> sensor poses: the one place where FASTRAK units and angle forms meet the body model.

Records carry device units (inches or centimetres; degrees; quaternion q0 scalar; direction cosines as rows of
the attitude matrix). Poses are metres and rotation matrices in the transmitter frame (+X forward, +Y right,
+Z down) whose columns are the receiver's axes: ``p_transmitter = R @ p_receiver + position``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from armnet.poses import Poses, SensorTrack
from armnet.rotations import (
    euler_deg_from_matrix,
    matrix_from_euler_deg,
    matrix_from_quaternion,
    quaternion_from_matrix,
)

from .codec import Record

#: metres per device length unit ("in" is the take files' spelling of inches)
METRES_PER_UNIT = {"inches": 0.0254, "in": 0.0254, "cm": 0.01}
#: the ASCII item codes a pose is written as, and the order rotations are read back (best first)
POSE_CODES = (2, 4, 5, 6, 7, 11)


def metres_per_unit(units: str) -> float:
    try:
        return METRES_PER_UNIT[units]
    except KeyError:
        raise ValueError(f"FASTRAK units must be 'inches' (or 'in') or 'cm', not {units!r}") from None


def values_to_poses(values: dict[int, np.ndarray], units: str) -> Poses:
    """Arrays of device values by item code ((N,3) for 2/4/5/6/7, (N,4) for 11) -> Poses in metres.

    Rotation comes from the quaternion if present, else the three direction-cosine rows, else Euler angles,
    else identity; position from item 2, else zero."""
    scale = metres_per_unit(units)
    n = len(next(iter(values.values()))) if values else 0
    pos = np.asarray(values[2], float) * scale if 2 in values else np.zeros((n, 3))
    if 11 in values:
        rot = matrix_from_quaternion(np.asarray(values[11], float))
    elif all(c in values for c in (5, 6, 7)):
        rot = np.stack([np.asarray(values[c], float) for c in (5, 6, 7)], axis=-2)  # items are rows of M
    elif 4 in values:
        a = np.asarray(values[4], float)
        rot = matrix_from_euler_deg(a[:, 0], a[:, 1], a[:, 2])
    else:
        rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    return Poses(pos, rot)


def records_to_poses(records: Sequence[Record], units: str) -> dict[int, Poses]:
    """Records (any stations, in arrival order) -> per-station Poses in metres, in each station's record order."""
    by_station: dict[int, list[Record]] = {}
    for r in records:
        by_station.setdefault(r.station, []).append(r)
    out = {}
    for station, recs in by_station.items():
        codes = [c for c in POSE_CODES if all(c in r.values for r in recs)]
        values = {c: np.array([r.values[c] for r in recs], float) for c in codes}
        if not values:
            values = {2: np.zeros((len(recs), 3))}
        out[station] = values_to_poses(values, units)
    return out


def poses_to_values(poses: Poses, units: str, codes: Sequence[int] = POSE_CODES) -> dict[int, np.ndarray]:
    """Poses (metres, matrices) -> arrays of device values by item code, vectorised over frames."""
    scale = metres_per_unit(units)
    out: dict[int, np.ndarray] = {}
    for code in codes:
        if code == 2:
            out[2] = poses.pos / scale
        elif code == 4:
            out[4] = euler_deg_from_matrix(poses.rot)
        elif code in (5, 6, 7):
            out[code] = poses.rot[:, code - 5, :]
        elif code == 11:
            out[11] = quaternion_from_matrix(poses.rot)
        else:
            raise ValueError(f"item {code} is not a pose quantity")
    return out


def track_to_record_values(track: SensorTrack, units: str, codes: Sequence[int] = POSE_CODES
                           ) -> dict[int, dict[int, np.ndarray]]:
    """A SensorTrack -> per station, device values by item code as (N,k) arrays (item 16: the buttons, (N,1)).

    Row ``i`` of each array is sample ``track.t[i]``: what the device would report for that sample."""
    out = {}
    for station, poses in track.stations.items():
        values = poses_to_values(poses, units, codes)
        buttons = track.buttons.get(station)
        values[16] = (np.zeros(len(poses)) if buttons is None else np.asarray(buttons, float))[:, None]
        out[station] = values
    return out


def track_to_records(track: SensorTrack, units: str = "inches", codes: Sequence[int] = (2, 11)) -> list[Record]:
    """Records for every sample and station of a track, stamped with ``track.t``, stations in order per sample
    (what a recorder would have received from a device reporting this motion exactly)."""
    values = track_to_record_values(track, units, codes)
    stations = sorted(values)
    rows = {s: {c: values[s][c].tolist() for c in (*codes, 16)} for s in stations}
    has_button = {s: s in track.buttons for s in stations}
    out = []
    for i, t in enumerate(np.asarray(track.t, float).tolist()):
        for s in stations:
            v = {c: tuple(rows[s][c][i]) for c in codes}
            if has_button[s]:
                v[16] = tuple(rows[s][16][i])
            out.append(Record(s, " ", v, t))
    return out
