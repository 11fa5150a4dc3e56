"""The hand sensor's offset to the wrist, measured from a short known motion: the wrist pivot.

A hand sensor sits a few centimetres from the wrist, and each session puts it somewhere a little different (a
re-strapped sensor, another grip of the 3D mouse). The network and the IK read the wrist, ``w = p + R_s A O``
(:func:`armnet.body.part_poses`), so an offset ``O`` that is 1.5 cm off moves every elbow by about a centimetre
(docs/training.md, "Calibration: how the sensors sit": the offsets, not the turns, are what a re-attached sensor
costs). The turns are trained for; the offset is measured here.

The motion: the forearm rests still (on a table, or the other hand holds it) and the hand waves about the wrist for
a few seconds, bending up and down and side to side. The wrist centre ``c`` then stays put in the room while the
sensor turns about it, so for every sample ``i`` (transmitter frame)::

    p_i + R_i v = c

with ``v`` the wrist in the sensor's own axes: the classic pivot calibration of a tracked pointer (and the
functional joint-centre methods of biomechanics), linear least squares in the six unknowns ``(v, c)``. The wrist is
not an ideal ball joint and the forearm is never perfectly still; the fit's RMS residual says how well the motion
matched (:data:`MAX_RMS_M`), and a motion that turns about one axis only leaves ``v`` unknown along that axis
(:data:`MIN_SPREAD_DEG` for the second-largest spread of the turns). ``O = A^T v`` (:func:`offset_from_pivot`)
is then exact whatever the sensor's mounting rotation, since the calibration's ``R_s A`` reads ``v`` back.

Metres, seconds, degrees where named. Needs no body measurements, no torso sensor and no network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armnet.body import Calibration, SensorOffset
from armnet.poses import Poses
from armnet.rotations import quaternion_from_matrix

MIN_FRAMES = 30          # about a second at the FASTRAK's 30 Hz with four stations
MIN_SPREAD_DEG = 8.0     # second-largest standard deviation of the turns: two axes of wrist motion
MAX_RMS_M = 0.01         # a wrist centre that moved more than this is not a pivot (the forearm moved)
OUTLIER_FACTOR = 3.0     # samples further than this many RMS from the centre are dropped once, then refitted
HAND_PARTS = ("right_hand", "left_hand")


class PivotError(ValueError):
    """The motion does not determine the wrist: too short, turning about one axis, or not about a fixed point."""


@dataclass(frozen=True)
class PivotFit:
    """``wrist_in_sensor_m`` (3,) sensor axes; ``centre_m`` (3,) the wrist in the transmitter frame; ``rms_m`` the
    residual; ``spread_deg`` (3,) standard deviations of the turns about their principal axes, largest first;
    ``frames`` used / ``frames_given``."""

    wrist_in_sensor_m: np.ndarray
    centre_m: np.ndarray
    rms_m: float
    spread_deg: np.ndarray
    frames: int
    frames_given: int

    def to_dict(self) -> dict:
        return {"wrist_in_sensor_m": self.wrist_in_sensor_m.tolist(), "centre_m": self.centre_m.tolist(),
                "rms_m": self.rms_m, "spread_deg": self.spread_deg.tolist(), "frames": self.frames,
                "frames_given": self.frames_given}


def turn_spread_deg(rot: np.ndarray) -> np.ndarray:
    """Standard deviations (degrees, largest first) of the rotations (N,3,3) about their principal axes: the
    rotation vectors of each turn from the chordal mean rotation, their covariance's square-rooted eigenvalues."""
    q = quaternion_from_matrix(rot)  # (N,4) w, x, y, z
    q = q * np.where(q @ q[0] < 0, -1.0, 1.0)[:, None]
    mean = q.mean(axis=0)
    mean /= np.linalg.norm(mean)
    w0, v0 = mean[0], -mean[1:]  # mean^-1 * q_i, as a rotation vector
    w = w0 * q[:, 0] - q[:, 1:] @ v0
    v = w0 * q[:, 1:] + q[:, :1] * v0[None] + np.cross(v0[None], q[:, 1:])
    s = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, np.abs(w))
    axis = v * (np.sign(w)[:, None] / np.maximum(s, 1e-12)[:, None])
    rv = axis * angle[:, None]
    ev = np.linalg.eigvalsh(np.cov(rv.T))[::-1]
    return np.degrees(np.sqrt(np.clip(ev, 0.0, None)))


def _solve(pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(pos)
    a = np.concatenate([rot, np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    x, *_ = np.linalg.lstsq(a, -pos.reshape(3 * n), rcond=None)
    v, c = x[:3], x[3:]
    resid = np.linalg.norm(pos + rot @ v - c, axis=1)
    return v, c, resid


def fit_pivot(poses: Poses, *, what: str = "wrist pivot") -> PivotFit:
    """Least-squares wrist point of one sensor's poses (transmitter frame, metres) during a wrist pivot. Raises
    :class:`PivotError` naming ``what`` (e.g. the take and station) when the motion cannot determine it."""
    pos = np.asarray(poses.pos, float).reshape(-1, 3)
    rot = np.asarray(poses.rot, float).reshape(-1, 3, 3)
    good = np.isfinite(pos).all(axis=1) & np.isfinite(rot).all(axis=(1, 2))
    pos, rot = pos[good], rot[good]
    if len(pos) < MIN_FRAMES:
        raise PivotError(f"{what}: {len(pos)} usable samples, need at least {MIN_FRAMES} (a few seconds of motion)")
    spread = turn_spread_deg(rot)
    if spread[0] < MIN_SPREAD_DEG:
        raise PivotError(f"{what}: the hand hardly turned (spread {spread[0]:.0f} deg, need {MIN_SPREAD_DEG:.0f} deg "
                         f"on two axes): bend the wrist up and down and side to side")
    if spread[1] < MIN_SPREAD_DEG:
        raise PivotError(f"{what}: the hand turned about one axis only (spread {spread[0]:.0f} deg and "
                         f"{spread[1]:.0f} deg, need {MIN_SPREAD_DEG:.0f} deg on two): bend the wrist up and down "
                         f"and side to side")
    v, c, resid = _solve(pos, rot)
    rms = float(np.sqrt(np.mean(resid ** 2)))
    keep = resid <= OUTLIER_FACTOR * max(rms, 1e-4)
    if keep.sum() >= MIN_FRAMES and not keep.all():
        pos, rot = pos[keep], rot[keep]
        v, c, resid = _solve(pos, rot)
        rms = float(np.sqrt(np.mean(resid ** 2)))
        spread = turn_spread_deg(rot)  # of the samples the fit used
    if rms > MAX_RMS_M:
        raise PivotError(f"{what}: the wrist moved by {rms * 100:.1f} cm RMS during the pivot (at most "
                         f"{MAX_RMS_M * 100:.1f} cm): rest the forearm and turn only the hand")
    return PivotFit(v, c, rms, spread, len(pos), int(good.size))


def offset_from_pivot(calibration: Calibration, part: str, fit: PivotFit) -> Calibration:
    """``calibration`` with ``part``'s offset O set from ``fit`` (``O = A^T v``, its axes A kept); a hand only (the
    torso's frame also goes through the torso correction, which this does not undo)."""
    if part not in HAND_PARTS:
        raise ValueError(f"wrist pivot: {part} is not a hand (one of {', '.join(HAND_PARTS)})")
    if part not in calibration.stations.values():
        raise ValueError(f"wrist pivot: the calibration has no station for {part}")
    old = calibration.offset(part)
    offsets = dict(calibration.offsets)
    offsets[part] = SensorOffset(old.axes, old.axes.T @ fit.wrist_in_sensor_m)
    return Calibration(calibration.measurements, dict(calibration.stations), offsets, calibration.torso_correction)
