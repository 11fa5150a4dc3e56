"""One path from records to bones, for every N: a take's (or a live stream's) complete frames, each with its
sample index and device time (:mod:`armnet.device_clock`), as sensor poses by station; those through
:func:`armnet.rig_pose.solve_body` (the bake and ``predict`` N frames; a live frame, N = 1, from its records in
plain floats: :func:`solve_frame_records`, equal to the batch's row); and rig poses resampled onto any times
(scene frames) from the device samples: root location linear, bone rotations by slerp.

The complete-frame rule (:mod:`armnet.fastrak.frames`): a record whose station is not above the previous record's
starts a new output cycle; a frame is the cycle's records when every wanted station reported in it. Here it is
applied column-wise to a take's rows (no Python object per row); ``FrameAssembler`` applies it record by record
live, and both give the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from armnet.device_clock import DeviceTimes, device_times
from armnet.poses import Poses
from armnet.rig_pose import solve_one
from armnet.small_body import record_poses

HAS_POS, HAS_EULER, HAS_QUAT = 1, 2, 4  # armnet.takes row presence bits (one place: armnet.takes)


def complete_frame_rows(stations: np.ndarray, wanted: Sequence[int]) -> np.ndarray:
    """Row indices (F, n) of every complete frame of a record stream (stations (N,) in arrival order), columns in
    increasing station order: only the ``wanted`` stations' records count (others are skipped, as a reader
    filtering them out would)."""
    wanted = np.asarray(sorted(int(s) for s in wanted), dtype=np.int64)
    n = len(wanted)
    st = np.asarray(stations, dtype=np.int64)
    keep = np.flatnonzero(np.isin(st, wanted))
    s = st[keep]
    if not len(s):
        return np.zeros((0, n), dtype=np.int64)
    new = np.ones(len(s), dtype=bool)
    new[1:] = s[1:] <= s[:-1]
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, len(s)))
    # strictly increasing stations from the wanted set, n of them: exactly the wanted stations
    full = starts[counts == n]
    rows = full[:, None] + np.arange(n)[None, :]
    return keep[rows]


def rows_to_poses(rows: np.ndarray, units: str) -> Poses:
    """Take rows (``armnet.takes.RECORD_DTYPE``) of one station as sensor poses, transmitter frame, metres: the
    quaternion where every row has one, else Euler angles (``armnet.fastrak.sensor_poses.values_to_poses``)."""
    from armnet.fastrak.sensor_poses import values_to_poses

    fields = rows["fields"]
    values = {}
    if not np.all(fields & HAS_POS):
        raise ValueError("rows without a position")
    values[2] = rows["pos"]
    if np.all(fields & HAS_QUAT):
        values[11] = rows["quat"]
    elif np.all(fields & HAS_EULER):
        values[4] = rows["euler_deg"]
    else:
        raise ValueError("rows without an orientation (neither item 11 nor 4 in every row)")
    return values_to_poses(values, {"in": "inches"}.get(units, units))


@dataclass
class Frames:
    """N complete frames: ``index`` (N,) device sample index and ``device_s`` (N,) device time of each frame's
    last record, ``arrival_s`` (N,) its host arrival time, ``rows`` (N, n) row numbers in the take, ``sensors``
    station -> Poses (N, transmitter frame, metres) and ``buttons`` station -> (N,) stylus state where recorded."""

    index: np.ndarray
    device_s: np.ndarray
    arrival_s: np.ndarray
    rows: np.ndarray
    sensors: dict[int, Poses]
    buttons: dict[int, np.ndarray]
    clock: DeviceTimes

    def __len__(self) -> int:
        return len(self.index)

    def slice(self, i0: int, i1: int) -> "Frames":
        """Frames i0..i1-1 (a chunk for bounded-memory solving)."""
        return Frames(self.index[i0:i1], self.device_s[i0:i1], self.arrival_s[i0:i1], self.rows[i0:i1],
                      {s: p[i0:i1] for s, p in self.sensors.items()},
                      {s: b[i0:i1] for s, b in self.buttons.items()}, self.clock)


def frames_from_rows(rows: np.ndarray, units: str, stations: Sequence[int], active: Sequence[int] | None = None,
                     clock: DeviceTimes | None = None) -> Frames:
    """A take's rows -> its complete frames of ``stations`` (:func:`complete_frame_rows`), timed by the device clock
    over all rows (``active``: the device's active stations, default those present)."""
    if clock is None:
        clock = device_times(rows["station"], rows["arrival_s"], active)
    fr = complete_frame_rows(rows["station"], stations)
    last = fr[:, -1] if len(fr) else np.zeros(0, np.int64)
    stations = sorted(int(s) for s in stations)
    sensors, buttons = {}, {}
    for j, s in enumerate(stations):
        r = rows[fr[:, j]]
        sensors[s] = rows_to_poses(r, units) if len(r) else Poses(np.zeros((0, 3)), np.zeros((0, 3, 3)))
        if len(r) and np.all(r["fields"] & 8):
            buttons[s] = r["stylus"].astype(int)
    return Frames(clock.index[last], clock.device_s[last], rows["arrival_s"][last].astype(float), fr, sensors,
                  buttons, clock)


def frames_from_track(track) -> Frames:
    """A ``armnet.poses.SensorTrack`` (virtual sensors over BVH or procedural motion: every station at every
    sample) as its N complete frames, frame i at the track's time ``t[i]`` (seconds): the frames ``armnet predict``
    solves, and the frames a take written from the track (``armnet convert-bvh``) reads back."""
    t = np.asarray(track.t, float)
    n = len(t)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0 / 120.0
    clock = DeviceTimes(np.arange(n, dtype=np.int64), t, dt, 0.0, 1.0)
    return Frames(clock.index, t, t, np.zeros((n, 0), np.int64), dict(track.stations), dict(track.buttons), clock)


def frames_anchor(frames: Frames, calibration) -> Poses:
    """The stage anchor of ``frames``: their first frame's torso (:func:`armnet.rig_pose.stage_anchor`), what
    :func:`solve_frames` takes when given none; what ``armnet convert-bvh`` writes in its takes' headers."""
    from armnet.body import part_poses
    from armnet.rig_pose import stage_anchor

    parts = part_poses({s: p[:1] for s, p in frames.sensors.items()}, calibration)
    if "torso" not in parts:
        raise ValueError(f"no torso sensor in the frames (stations {sorted(frames.sensors)})")
    return stage_anchor(parts["torso"])


def solve_frames(solver, frames: Frames, calibration, predictor, anchor: Poses | None = None, passive=None):
    """Frames (N >= 1) -> :class:`armnet.rig_pose.BodySolve` on the device's clock (the one call live, bake and
    predict make; ``solver`` None: no rig, as ``predict``); ``passive``: the rig's in-between bones per frame
    (:meth:`armnet.rig_pose.RigSolver.solve`)."""
    from armnet.rig_pose import solve_body

    return solve_body(solver, frames.sensors, calibration, predictor, anchor=anchor, t=frames.device_s,
                      passive=passive)


def solve_frame_records(solver, frame: dict, units: str, calibration, predictor, anchor: Poses | None = None,
                        t: float | None = None, passive=None):
    """One complete live frame (station -> Record, device units) -> :class:`armnet.rig_pose.BodySolve` at device
    time ``t`` (s): :func:`solve_frames`' path for N = 1 in plain floats from the records on
    (:func:`armnet.small_body.record_poses`, :func:`armnet.rig_pose.solve_one`), equal to the batch's row."""
    return solve_one(solver, record_poses(frame, units), calibration, predictor, anchor=anchor, t=t, passive=passive)


# ------------------------------------------------------------------------------------------------ resampling
def slerp(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) with weights w (...,) in [0, 1], along the shorter
    arc; w = 0 gives q0 and w = 1 gives q1 exactly (as given)."""
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    w = np.asarray(w, float)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1_given = q1
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(small, w, np.sin(w * theta) / safe)
    out = a * q0 + b * q1
    out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    return np.where(w <= 0, q0, np.where(w >= 1, q1_given, out))


ON_SAMPLE = 1e-6  # a query within this fraction of a sample interval of a sample is that sample


def resample_times(t_samples: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For query times ``t``: the sample before (index i, clamped to the ends) and the weight of sample i+1
    (0 at or before the first sample, 1 at or after the last; exactly 0 or 1 within ``ON_SAMPLE`` of a sample, so
    scene frames on the device's samples, e.g. 30 fps over 30 frames/s, take the samples themselves)."""
    ts = np.asarray(t_samples, float)
    t = np.asarray(t, float)
    if len(ts) == 1:
        return np.zeros(len(t), dtype=np.int64), np.zeros(len(t))
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
    w = np.clip((t - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0)
    w[w <= ON_SAMPLE] = 0.0
    w[(w >= 1.0 - ON_SAMPLE) | (ts[i + 1] == t)] = 1.0
    return i, w


def resample_pose(t_samples: np.ndarray, quats: np.ndarray, root: np.ndarray, t: np.ndarray):
    """Rig poses at device-sample times -> at times ``t``: quats (N,B,4) by slerp, root (N,3) linearly; a time on
    a sample takes it as it is (only the others are interpolated)."""
    i, w = resample_times(t_samples, t)
    j = np.minimum(i + 1, len(t_samples) - 1)
    k = np.where(w >= 1.0, j, i)
    q, r = quats[k], root[k]
    f = np.flatnonzero((w > 0.0) & (w < 1.0))
    if len(f):
        i, j, w = i[f], j[f], w[f]
        q[f] = slerp(quats[i], quats[j], np.broadcast_to(w[:, None], quats[i].shape[:-1]))
        r[f] = root[i] * (1.0 - w[:, None]) + root[j] * w[:, None]
    return q, r


def scene_key_times(device_s: np.ndarray, fps: float, frame_start: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """One key per scene frame over a take's span: scene frame numbers (M,) from ``frame_start`` and their device
    times (M,) seconds, the first frame at the first device sample (fps: scene frames per second)."""
    t = np.asarray(device_s, float)
    if not len(t) or fps <= 0:
        raise ValueError("scene key times need at least one sample and a positive frame rate")
    m = int(np.floor((t[-1] - t[0]) * fps + 1e-6)) + 1
    j = np.arange(m)
    return frame_start + j.astype(float), t[0] + j / fps


CHUNK_FRAMES = 2048  # frames solved per call in a bake: bounded memory (and heap), still vectorised


@dataclass
class TakePose:
    """A whole take solved on the rig, only what keys need: ``bones`` (D names), ``quats`` (N,D,4) float64 local
    pose quaternions (consecutive ones in the same hemisphere), ``root`` (N,3) root location, ``t`` (N,) device
    times, ``anchor`` the stage frame, ``first`` the first chunk's full solve (a BodySolve, for inspection)."""

    bones: list[str]
    quats: np.ndarray
    root: np.ndarray
    t: np.ndarray
    anchor: Poses
    first: object


def solve_take_pose(solver, frames: Frames, calibration, predictor, anchor: Poses | None = None,
                    chunk: int = CHUNK_FRAMES, passive=None) -> TakePose:
    """Every frame through :func:`solve_frames` in chunks of ``chunk`` frames (a temporal predictor keeps its
    history across chunks, so the result equals one call), keeping only bone quaternions and root locations."""
    n = len(frames)
    quats = root = None
    first = bones = None
    for i0 in range(0, n, chunk):
        part = passive if passive is None or len(passive) == 1 else passive[i0:min(n, i0 + chunk)]
        body = solve_frames(solver, frames.slice(i0, min(n, i0 + chunk)), calibration, predictor, anchor, part)
        rp = body.rig
        if quats is None:
            bones, first, anchor = rp.bones, body, body.anchor
            quats = np.empty((n,) + rp.quats.shape[1:])
            root = np.empty((n, 3))
        quats[i0:i0 + len(rp.quats)] = rp.quats
        root[i0:i0 + len(rp.quats)] = rp.root_location
        del body, rp
    return TakePose(bones, make_continuous(quats), root, frames.device_s, anchor, first)


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs in place along axis 0 (time) so consecutive ones share a hemisphere (as
    :func:`armnet.rig_pose.continuous_quaternions`, without a copy of a whole take); returns ``q``."""
    if len(q) > 1:
        flip = np.einsum("i...k,i...k->i...", q[1:], q[:-1]) < 0   # each against its predecessor as given
        flips = np.logical_xor.accumulate(flip, axis=0)            # an odd number of flips before it
        np.negative(q[1:], out=q[1:], where=flips[..., None])
    return q


def resample_take_pose(pose: TakePose, t: np.ndarray, chunk: int = 4 * CHUNK_FRAMES):
    """:func:`resample_pose` of a solved take at times ``t``, in chunks (bounded temporaries); quats (M,D,4)
    kept in one hemisphere from key to key."""
    m = len(t)
    q = np.empty((m,) + pose.quats.shape[1:])
    r = np.empty((m, 3))
    for i0 in range(0, m, chunk):
        sl = slice(i0, min(m, i0 + chunk))
        q[sl], r[sl] = resample_pose(pose.t, pose.quats, pose.root, t[sl])
    return make_continuous(q), r
