"""The body model of the thesis (2.4, appendix A.1–A.3): user measurements, sensor offsets, the torso upright
correction, and everything expressed in the torso frame.

Torso (anatomical) frame: X to the subject's left, Y up, Z forward, origin between the shoulders. Every body part
uses the same axis convention. Metres and radians throughout.

Sensor to part (A.3.2, column-vector form of the thesis's row-vector ``[M^o] = [M^s][C][A][O]``)::

    R_part = R_sensor @ C @ A          (C only for the torso: the sit-upright correction, A.3.1)
    p_part = p_sensor + R_part @ O     (O: the offset in the part's own axes)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armnet.poses import Poses
from armnet.rotations import apply, cross, normalize

PARTS = ("torso", "head", "right_hand", "left_hand", "right_upper_arm", "left_upper_arm")
SIDES = ("right", "left")

# [A] for a sensor mounted with its x forward, y right and z down relative to the part (the FASTRAK's own
# convention for a sensor aligned with the transmitter): part X (left) = -y_s, Y (up) = -z_s, Z (forward) = x_s.
DEFAULT_SENSOR_AXES = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

# The thesis's [A_t] for its torso sensor (A.3.2): X^a = X^s, Y^a = -Z^s, Z^a = Y^s.
THESIS_TORSO_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

# World "up" in the FASTRAK transmitter frame (+Z is down).
TRANSMITTER_UP = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class Measurements:
    """A user's proportions in metres (thesis 2.1.2, table A.1).

    ``shoulder_half_width_m`` is the thesis's l_s: from the point between the shoulders to the right shoulder.
    ``right_shoulder_m`` generalises the thesis's ``S = (-l_s, 0, 0)`` to a 3-D shoulder from calibration.
    """

    shoulder_half_width_m: float
    upper_arm_m: float
    forearm_m: float
    right_shoulder_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("shoulder_half_width_m", "upper_arm_m", "forearm_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 < v < 2.0):
                raise ValueError(f"Measurements.{name} must be a length in metres in (0, 2), got {v!r}")

    @property
    def shoulder(self) -> np.ndarray:
        """The right shoulder in the torso frame, metres."""
        if self.right_shoulder_m is None:
            return np.array([-self.shoulder_half_width_m, 0.0, 0.0])
        return np.asarray(self.right_shoulder_m, dtype=float)

    @property
    def max_reach_m(self) -> float:
        """The thesis's ``max = l_s + l_ua + l_la`` (2.5.1), the scale of the hand position input."""
        return self.shoulder_half_width_m + self.upper_arm_m + self.forearm_m

    def to_dict(self) -> dict:
        d = {"shoulder_half_width_m": self.shoulder_half_width_m, "upper_arm_m": self.upper_arm_m,
             "forearm_m": self.forearm_m}
        if self.right_shoulder_m is not None:
            d["right_shoulder_m"] = [float(v) for v in self.right_shoulder_m]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Measurements":
        try:
            rs = d.get("right_shoulder_m")
            return cls(float(d["shoulder_half_width_m"]), float(d["upper_arm_m"]), float(d["forearm_m"]),
                       None if rs is None else tuple(float(v) for v in rs))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"bad measurements {d!r}: {exc}") from None


# Table A.1: participants A–N (shoulder half-width, upper arm, lower arm), metres.
THESIS_USERS: dict[str, Measurements] = {
    k: Measurements(*v)
    for k, v in {
        "A": (0.21, 0.37, 0.31), "B": (0.225, 0.34, 0.26), "C": (0.18, 0.33, 0.27), "D": (0.18, 0.305, 0.255),
        "E": (0.18, 0.29, 0.265), "F": (0.17, 0.29, 0.24), "G": (0.185, 0.34, 0.275), "H": (0.175, 0.31, 0.24),
        "I": (0.175, 0.33, 0.26), "J": (0.1925, 0.385, 0.305), "K": (0.215, 0.35, 0.28), "L": (0.20, 0.375, 0.30),
        "M": (0.1925, 0.38, 0.28), "N": (0.2025, 0.335, 0.285),
    }.items()
}


@dataclass(frozen=True)
class SensorOffset:
    """How a sensor maps onto its body part: axis swap ``axes`` [A] (3,3) and ``offset_m`` [O] in part axes."""

    axes: np.ndarray = field(default_factory=lambda: DEFAULT_SENSOR_AXES.copy())
    offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        a = np.asarray(self.axes, dtype=float).reshape(3, 3)
        if not np.allclose(a @ a.T, np.eye(3), atol=1e-6) or np.linalg.det(a) < 0:
            raise ValueError("SensorOffset.axes must be a rotation matrix")
        object.__setattr__(self, "axes", a)
        object.__setattr__(self, "offset_m", np.asarray(self.offset_m, dtype=float).reshape(3))

    def to_dict(self) -> dict:
        return {"axes": self.axes.tolist(), "offset_m": self.offset_m.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "SensorOffset":
        return cls(np.asarray(d["axes"], dtype=float), np.asarray(d["offset_m"], dtype=float))


DEFAULT_OFFSET = SensorOffset()


@dataclass(frozen=True)
class Calibration:
    """Everything that interprets raw sensor poses: measurements, per-part offsets, the torso correction [C]
    (3,3, from :func:`upright_correction`) and which station is on which part."""

    measurements: Measurements
    stations: dict[int, str]
    offsets: dict[str, SensorOffset] = field(default_factory=dict)
    torso_correction: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        for station, part in self.stations.items():
            if part not in PARTS:
                raise ValueError(f"station {station}: unknown body part {part!r} (expected one of {PARTS})")
        if "torso" not in self.stations.values():
            raise ValueError("a calibration needs a torso sensor: everything is expressed in the torso frame")
        object.__setattr__(self, "torso_correction", np.asarray(self.torso_correction, dtype=float).reshape(3, 3))

    def offset(self, part: str) -> SensorOffset:
        return self.offsets.get(part) or DEFAULT_OFFSET

    def to_dict(self) -> dict:
        return {
            "measurements": self.measurements.to_dict(),
            "stations": {str(k): v for k, v in self.stations.items()},
            "offsets": {k: v.to_dict() for k, v in self.offsets.items()},
            "torso_correction": self.torso_correction.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Calibration":
        try:
            return cls(
                Measurements.from_dict(d["measurements"]),
                {int(k): str(v) for k, v in d["stations"].items()},
                {k: SensorOffset.from_dict(v) for k, v in d.get("offsets", {}).items()},
                np.asarray(d.get("torso_correction", np.eye(3)), dtype=float),
            )
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"bad calibration: {exc!r}") from None


def upright_correction(initial_sensor_rot: np.ndarray, axes: np.ndarray = DEFAULT_SENSOR_AXES,
                       up: np.ndarray = TRANSMITTER_UP) -> np.ndarray:
    """The torso correction [C] from a sit-upright initialisation (A.3.1).

    The thesis's upright orientation [U] is taken as the torso part's initial heading with its tilt removed
    (Y along world up, Z the horizontal part of the initial forward axis). Then ``I @ C @ A = U`` at
    initialisation, i.e. ``C = I^-1 U A^-1``. ``initial_sensor_rot`` may be (3,3) or several samples (N,3,3),
    which are averaged.
    """
    rot = np.asarray(initial_sensor_rot, dtype=float).reshape(-1, 3, 3)
    part = rot @ axes
    forward = normalize(part[:, :, 2].mean(axis=0))
    up = normalize(np.asarray(up, dtype=float))
    forward = normalize(forward - np.dot(forward, up) * up)
    if not np.any(forward):
        raise ValueError("torso sensor's forward axis is vertical at initialisation: cannot find its heading")
    upright = np.stack([cross(up, forward), up, forward], axis=-1)
    initial = _mean_rotation(rot)
    return initial.T @ upright @ axes.T


def _mean_rotation(rot: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(rot.mean(axis=0))
    if np.linalg.det(u @ vt) < 0:
        u[:, -1] *= -1
    return u @ vt


def part_poses(sensor_poses: dict[int, Poses], calibration: Calibration) -> dict[str, Poses]:
    """Sensor poses by station (transmitter frame) -> body-part poses (transmitter frame), A.3.2."""
    parts: dict[str, Poses] = {}
    for station, poses in sensor_poses.items():
        part = calibration.stations.get(station)
        if part is None:
            continue
        off = calibration.offset(part)
        correction = calibration.torso_correction if part == "torso" else np.eye(3)
        rot = poses.rot @ (correction @ off.axes)
        parts[part] = Poses(poses.pos + apply(rot, off.offset_m), rot)
    return parts


def torso_frame(parts: dict[str, Poses]) -> dict[str, Poses]:
    """Every part relative to the torso (2.4.3); the torso itself becomes the identity."""
    torso = parts["torso"]
    return {name: p.relative_to(torso) for name, p in parts.items()}


def body_in_torso_frame(sensor_poses: dict[int, Poses], calibration: Calibration) -> dict[str, Poses]:
    """Sensor poses by station -> every calibrated part in the torso frame (the start of every arm solve)."""
    return torso_frame(part_poses(sensor_poses, calibration))


def elbow_from_upper_arm_sensor(upper_arm_pos: np.ndarray, shoulder: np.ndarray, upper_arm_m: float) -> np.ndarray:
    """2.4.3 step 2: the elbow ``E = S + l_ua * SA/|SA|`` from the upper-arm sensor position A (torso frame)."""
    return shoulder + upper_arm_m * normalize(np.asarray(upper_arm_pos) - shoulder)


def calibrate_upper_arm_offsets(sensor_poses: dict[int, Poses], calibration: Calibration,
                                min_spread_m: float = 0.05) -> Calibration:
    """The upper-arm sensors' offsets O measured from motion (the thesis measured the torso and arm offsets for each
    user, 2.4.2), so that the offset sensor point lies on the shoulder->elbow line as 2.4.3 step 2 needs.

    Seen from the upper-arm sensor, the wrist moves on a circle about the elbow (the elbow is a hinge; the circle's
    plane contains the elbow), whatever the rest of the arm does: the circle's centre, fitted by linear least
    squares to the wrist positions in the sensor's part frame (in their principal plane), is the elbow in that
    frame, which is on the bone line, so it becomes O (part axes). An arm that never bent (wrist spread below
    ``min_spread_m``) keeps the calibration's O. ``sensor_poses``: station -> sensor poses
    (transmitter frame, the same N frames for every station), e.g. a take's ``sensor_track().stations``. Returns a
    calibration with those offsets; the recorded poses stay raw."""
    offsets = dict(calibration.offsets)
    m = calibration.measurements
    for side in SIDES:
        part = f"{side}_upper_arm"
        if part not in calibration.stations.values() or f"{side}_hand" not in calibration.stations.values():
            continue
        zero = Calibration(m, calibration.stations, {**offsets, part: SensorOffset(calibration.offset(part).axes)},
                           calibration.torso_correction)
        parts = part_poses(sensor_poses, zero)
        raw, hand = parts[part], parts[f"{side}_hand"].pos
        local = np.einsum("nji,nj->ni", raw.rot, hand - raw.pos)  # wrist in the upper-arm part's axes
        local = local[np.isfinite(local).all(axis=1)]
        if len(local) < 10:
            continue
        mean = local.mean(0)
        _, sv, vt = np.linalg.svd(local - mean, full_matrices=False)
        if sv[0] / np.sqrt(len(local)) < min_spread_m / 4:
            continue
        uv = (local - mean) @ vt[:2].T  # the hinge plane
        # a circle of the forearm's radius through the wrist points; start on the side of the current O
        o_uv = (calibration.offset(part).offset_m - mean) @ vt[:2].T
        c = np.array([0.0, m.forearm_m if o_uv[1] >= 0 else -m.forearm_m])
        for _ in range(30):
            d = uv - c
            dist = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
            r = dist - m.forearm_m
            jac = -d / dist[:, None]
            step = np.linalg.lstsq(jac, -r, rcond=None)[0]
            c = c + step
            if np.linalg.norm(step) < 1e-7:
                break
        offsets[part] = SensorOffset(calibration.offset(part).axes, mean + c @ vt[:2])
    return Calibration(m, calibration.stations, offsets, calibration.torso_correction)
