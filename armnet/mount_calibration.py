"""The hand sensor's mounting measured from the motion itself (self-calibration, no known pose needed).

A hand sensor re-attached in another session, or a rig whose hand bone is turned differently from another's, gives
hand frames whose relation to the forearm differs by a constant rotation; the network reads the forearm (and so the
elbow) from that relation. What the sensors see fixes the constant part: on average the wrist is rigid, so the
elbow sits at one point ``v`` of the hand frame, and every frame's elbow ``w + R_h v`` is an upper arm away from
the calibrated shoulder::

    | w_i + R_i v - s | = l_ua        for every frame i (right arm, torso frame)

Least squares over ``v`` (Gauss-Newton, a prior pulling ``v`` to a forearm along the hand's +Y,
:func:`elbow_in_hand`) gives the mean forearm direction in the hand frame; :func:`mount_rotation` is the smallest
rotation ``M`` taking the hand's +Y there (and ``|v| - l_la`` how far the wrist estimate is off along it), and ``R_h @ M`` (:func:`calibrate_rotations`) is a hand frame whose +Y
is the take's mean forearm direction, whatever the mounting or the rig's hand bone. The roll about the forearm is
not observable this way and is left as it is.

Right arms in the torso frame (left arms mirrored first, ``armnet.ik.mirror_*``), metres and seconds.
:func:`calibrate_hand_axes` folds ``M`` into a :class:`armnet.body.Calibration`'s hand axes [A], for takes.
"""

from __future__ import annotations

import numpy as np

from armnet.rotations import axis_angle_matrix, cross, normalize

Y = np.array([0.0, 1.0, 0.0])
PRIOR_SD_M = 0.3       # a weak prior: only a take whose hand hardly turns stays near a forearm along +Y
RESIDUAL_SD_M = 0.02   # spread of |elbow - shoulder| - l_ua from wrist bend, clavicle motion and sensor error


def elbow_in_hand(hand_pos: np.ndarray, hand_rot: np.ndarray, shoulder: np.ndarray, upper_arm_m: float,
                  forearm_m: float, iterations: int = 20) -> np.ndarray:
    """The constant elbow point ``v`` (3,) of the hand frame (metres, hand axes) that best puts every frame's
    elbow ``w + R_h v`` at ``upper_arm_m`` from ``shoulder``. Frames (N,3), (N,3,3); non-finite frames are
    ignored; with no usable frame the prior ``(0, forearm_m, 0)`` is returned."""
    w = np.asarray(hand_pos, float).reshape(-1, 3)
    r = np.asarray(hand_rot, float).reshape(-1, 3, 3)
    ok = np.isfinite(w).all(1) & np.isfinite(r).all((1, 2))
    d, r = w[ok] - np.asarray(shoulder, float), r[ok]
    v0 = forearm_m * Y
    v = v0.copy()
    if not len(d):
        return v
    for _ in range(iterations):
        e = d + r @ v                       # elbow - shoulder per frame
        dist = np.maximum(np.linalg.norm(e, axis=1), 1e-9)
        res = (dist - upper_arm_m) / RESIDUAL_SD_M
        jac = np.einsum("ni,nij->nj", e / dist[:, None], r) / RESIDUAL_SD_M
        a = jac.T @ jac + np.eye(3) / PRIOR_SD_M**2
        g = jac.T @ res + (v - v0) / PRIOR_SD_M**2
        step = -np.linalg.solve(a, g)
        v = v + step
        if np.linalg.norm(step) < 1e-7:
            break
    return v


def mount_rotation(v: np.ndarray) -> np.ndarray:
    """The smallest rotation ``M`` (3,3) with ``M @ (0, 1, 0)`` along ``v`` (``v`` opposite to +Y: identity)."""
    u = normalize(np.asarray(v, float))
    axis = cross(Y, u)
    s, c = float(np.linalg.norm(axis)), float(u @ Y)
    if s < 1e-12:
        return np.eye(3)
    return axis_angle_matrix(axis, np.arctan2(s, c))


def wrist_shift_m(v: np.ndarray, forearm_m: float) -> float:
    """How far (metres) the true wrist lies from the sensor's wrist estimate along the fitted forearm ``v``: the
    elbow point is ``|v|`` from the estimate and ``forearm_m`` from the wrist. The offset across the forearm looks
    like a turn of the mounting and is not observable this way."""
    return float(np.linalg.norm(v)) - float(forearm_m)


def estimate_mount(hand_pos, hand_rot, shoulder, upper_arm_m: float, forearm_m: float, t=None,
                   seconds: float | None = None) -> tuple[np.ndarray, float]:
    """``(M, wrist shift)`` of one arm from its frames, or only those of its first ``seconds`` (needs ``t``):
    the mounting (3,3) and :func:`wrist_shift_m`, the wrist along the calibrated hand's +Y (metres)."""
    hand_pos, hand_rot = np.asarray(hand_pos, float), np.asarray(hand_rot, float)
    if seconds is not None and t is not None:
        t = np.asarray(t, float)
        first = t <= t[0] + seconds
        hand_pos, hand_rot = hand_pos[first], hand_rot[first]
    v = elbow_in_hand(hand_pos, hand_rot, shoulder, upper_arm_m, forearm_m)
    return mount_rotation(v), wrist_shift_m(v, forearm_m)


def calibrate_rotations(hand_rot: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """Hand frames (N,3,3) with the mounting removed: ``R_h @ M``."""
    return np.asarray(hand_rot, float) @ np.asarray(mount, float)


def calibrate_hand_axes(sensor_poses, calibration, wrist: bool = False):
    """A :class:`armnet.body.Calibration` whose hand axes [A] also remove each hand sensor's mounting, measured
    from ``sensor_poses`` (station -> transmitter-frame poses on one time base, e.g. a session's first
    seconds of frames). The offset O turns with the axes (``M^T O``), so the wrist stays where it
    was (``wrist``: moved by :func:`wrist_shift_m` along the calibrated +Y). A left hand is measured mirrored and its ``M`` mirrored back (``A_left @ D M D``, D the YZ mirror)."""
    from armnet.body import Calibration, SensorOffset, body_in_torso_frame
    from armnet.ik import MIRROR, mirror_points, mirror_rotations

    parts = body_in_torso_frame(sensor_poses, calibration)
    m = calibration.measurements
    offsets = dict(calibration.offsets)
    for side in ("right", "left"):
        part = f"{side}_hand"
        if part not in parts:
            continue
        pos, rot = parts[part].pos, parts[part].rot
        if side == "left":
            pos, rot = mirror_points(pos), mirror_rotations(rot)
        v = elbow_in_hand(pos, rot, m.shoulder, m.upper_arm_m, m.forearm_m)
        mount = mount_rotation(v)
        if side == "left":
            mount = MIRROR @ mount @ MIRROR
        off = calibration.offset(part)
        shift = wrist_shift_m(v, m.forearm_m) * Y if wrist else np.zeros(3)
        offsets[part] = SensorOffset(off.axes @ mount, mount.T @ off.offset_m + shift)
    return Calibration(m, calibration.stations, offsets, calibration.torso_correction)
