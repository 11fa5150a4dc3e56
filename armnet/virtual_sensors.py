"""Virtual FASTRAK sensors: whole-body motion -> the :class:`SensorTrack` a tracker would report, plus the
:class:`armnet.body.Calibration` that interprets it.

Any :class:`armnet.poses.BodyMotion` works (BVH through ``armnet.mocap``, procedural motion). Sensors, each a pose
in the FASTRAK transmitter frame (+X forward, +Y right, +Z down, metres):

- ``torso``: on the sternum below and in front of the point between the shoulders, mounted on the chest's slope
  (tilted ``torso_tilt_rad`` about the torso's X; the calibration's torso correction [C] undoes it);
- ``head``: on top of the head (the HMD); ``right_hand``/``left_hand``: a 3D mouse held in the hand, whose offset
  reaches the wrist;
- ``right_upper_arm``/``left_upper_arm``: ground truth, on the outside of the upper arm; its offset lands on the
  shoulder->elbow line, so ``armnet.body.elbow_from_upper_arm_sensor`` recovers the elbow.

Each sensor's true mounting is ``R_sensor = R_part @ E @ A^T`` and ``p_sensor = p_part - R_part @ O`` (E the
mounting error, identity without imperfections), the inverse of ``armnet.body.part_poses``.

Transmitter placement (decision): behind the subject, ``transmitter_m`` = 0.5 m behind and 0.3 m below the
initial point between the shoulders, its +X along the subject's initial horizontal heading, +Z down. The subject
is then in the FASTRAK's default +X hemisphere. "Up" is ``motion.meta["up"]`` (BVH: +Y), else the motion's mean
torso Y axis.

Imperfections (:class:`Imperfections`, all optional): white noise of the FASTRAK manual's static accuracy
(0.08 cm RMS per position axis, 0.15 deg RMS per orientation axis); a smooth, fixed position distortion of the
room bounded by the thesis's +-2 cm in-room accuracy; re-attachment error (the calibration's offsets and axes
differ from the true mounting, the measurements from the true proportions); sampling at 120/N Hz for N stations
(or ``rate_hz``), all stations sampled at the same instants.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from armnet.body import DEFAULT_SENSOR_AXES, PARTS, Calibration, Measurements, SensorOffset, upright_correction
from armnet.features import sample_at
from armnet.ik import forearm_frame, upper_arm_frame
from armnet.poses import BodyMotion, Poses, SensorTrack
from armnet.rotations import apply, axis_angle_matrix, normalize, orthonormalize, rot_x, transpose

SIDES = ("right", "left")
DEFAULT_STATIONS = {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand", 5: "right_upper_arm",
                    6: "left_upper_arm"}
FASTRAK_RATE_HZ = 120.0


def _default_offsets() -> dict[str, np.ndarray]:
    """O per part (part axes, metres): the vector from the sensor to the point it stands for."""
    return {
        "torso": np.array([0.0, 0.12, -0.08]),  # sensor 12 cm below, 8 cm in front of the shoulders' midpoint
        "head": np.array([0.0, -0.12, -0.03]),  # on top of the head, slightly forward of the head joint
        "right_hand": np.array([0.0, 0.07, -0.03]),  # mouse in the palm, 7 cm toward the fingers
        "left_hand": np.array([0.0, 0.07, -0.03]),
        "right_upper_arm": np.array([0.05, 0.0, 0.0]),  # on the outside (-X) of the right arm
        "left_upper_arm": np.array([-0.05, 0.0, 0.0]),
    }


@dataclass
class Placement:
    """Where the sensors sit: offsets O and axes A per part, the torso sensor's slope, where along the upper arm
    its sensor's bone point lies (fraction of shoulder->elbow), and the transmitter relative to the subject's
    initial heading frame (right, up, forward; metres)."""

    offsets: dict[str, np.ndarray] = field(default_factory=_default_offsets)
    axes: dict[str, np.ndarray] = field(default_factory=dict)
    torso_tilt_rad: float = np.radians(20.0)
    upper_arm_fraction: float = 0.6
    transmitter_m: tuple[float, float, float] = (0.0, -0.3, -0.5)

    def axes_of(self, part: str) -> np.ndarray:
        return np.asarray(self.axes.get(part, DEFAULT_SENSOR_AXES), dtype=float)


@dataclass
class Imperfections:
    """FASTRAK-like errors; the defaults are the manual's and the thesis's figures. Zero switches one off."""

    position_noise_m: float = 0.0008
    orientation_noise_rad: float = np.radians(0.15)
    distortion_m: float = 0.02
    distortion_wavelength_m: float = 1.5
    reattach_offset_m: float = 0.01
    reattach_rotation_rad: float = np.radians(3.0)
    measurement_error_m: float = 0.005
    upright_calibration: bool = False
    resample: bool = True
    rate_hz: float | None = None  # sampling rate when resampling; None: the FASTRAK's 120 Hz / stations

    @classmethod
    def none(cls) -> "Imperfections":
        return cls(0.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, False, False)


@dataclass
class VirtualCapture:
    """What :func:`sensor_track` made: the ``track``, its ``calibration``, the ``transmitter`` pose in the
    motion's world (1 frame), and the ``motion`` at the track's times (world frame, ground truth)."""

    track: SensorTrack
    calibration: Calibration
    transmitter: Poses
    motion: BodyMotion

    def to_world(self, poses: Poses) -> Poses:
        """Transmitter-frame poses back in the motion's world frame."""
        return Poses(self.points_to_world(poses.pos), self.transmitter.rot[0] @ poses.rot)

    def points_to_world(self, p: np.ndarray) -> np.ndarray:
        """Transmitter-frame points (N,3) in the motion's world frame."""
        return apply(self.transmitter.rot[0], p) + self.transmitter.pos[0]


def measurements_from_motion(motion: BodyMotion) -> Measurements:
    """The subject's proportions from the joints: half the shoulder distance, shoulder->elbow, elbow->wrist
    (medians over frames, averaged over the sides)."""
    med = lambda a, b: float(np.median(np.linalg.norm(a - b, axis=-1)))  # noqa: E731
    return Measurements(
        0.5 * med(motion.shoulder["left"], motion.shoulder["right"]),
        0.5 * sum(med(motion.shoulder[s], motion.elbow[s]) for s in SIDES),
        0.5 * sum(med(motion.elbow[s], motion.wrist[s]) for s in SIDES),
    )


def upper_arm_poses(motion: BodyMotion, side: str, fraction: float) -> Poses:
    """The upper-arm part: a point ``fraction`` of the way from shoulder to elbow, with the body model's
    upper-arm frame (``armnet.ik.upper_arm_frame``)."""
    s, e, w = motion.shoulder[side], motion.elbow[side], motion.wrist[side]
    forearm = forearm_frame(e, w, motion.hand[side].rot)
    return Poses(s + fraction * (e - s), upper_arm_frame(s, e, w, forearm))


def part_poses_of(motion: BodyMotion, part: str, placement: Placement) -> Poses:
    """World poses of one body part of ``motion``."""
    if part == "torso":
        return motion.torso
    if part == "head":
        return motion.head
    side, kind = part.split("_", 1)
    if kind == "hand":
        return motion.hand[side]
    return upper_arm_poses(motion, side, placement.upper_arm_fraction)


def transmitter_pose(motion: BodyMotion, placement: Placement) -> Poses:
    """The transmitter in the world (see the module docstring): columns X forward, Y right, Z down."""
    up = normalize(np.asarray(motion.meta.get("up", motion.torso.rot[:, :, 1].mean(axis=0)), dtype=float))
    fwd = motion.torso.rot[0, :, 2]
    fwd = fwd - np.dot(fwd, up) * up
    if np.linalg.norm(fwd) < 1e-6:
        raise ValueError("the torso faces straight up or down at the first frame: no heading for the transmitter")
    fwd = normalize(fwd)
    right = np.cross(fwd, up)
    rot = np.stack([fwd, right, -up], axis=-1)
    r, u, f = placement.transmitter_m
    origin = motion.torso.pos[0] + r * right + u * up + f * fwd
    return Poses(origin[None], rot[None])


def resample_motion(motion: BodyMotion, t: np.ndarray) -> BodyMotion:
    """``motion`` at times ``t`` (s): positions linear, rotations linear then re-orthonormalised. The meta's
    ``frames`` (source frame numbers) no longer apply and are dropped."""
    pos = lambda p: sample_at(motion.t, p, t)  # noqa: E731
    rot = lambda r: orthonormalize(sample_at(motion.t, r.reshape(-1, 9), t).reshape(-1, 3, 3))  # noqa: E731
    poses = lambda p: Poses(pos(p.pos), rot(p.rot))  # noqa: E731
    return BodyMotion(
        np.asarray(t, float), poses(motion.torso), poses(motion.head),
        {s: pos(v) for s, v in motion.shoulder.items()}, {s: pos(v) for s, v in motion.elbow.items()},
        {s: pos(v) for s, v in motion.wrist.items()}, {s: poses(v) for s, v in motion.hand.items()},
        {k: v for k, v in motion.meta.items() if k != "frames"})


def sensor_track(motion: BodyMotion, placement: Placement | None = None, imperfections: Imperfections | None = None,
                 seed: int = 0, parts=PARTS, stations: dict[int, str] | None = None,
                 measurements: Measurements | None = None) -> VirtualCapture:
    """Virtual sensors on ``motion``: the track (transmitter frame) and its calibration.

    ``parts`` chooses the sensors (station numbers from ``DEFAULT_STATIONS`` unless ``stations`` maps them);
    ``imperfections`` None means perfect sensors at the motion's own times; ``seed`` makes the errors repeatable.
    ``measurements`` default: :func:`measurements_from_motion`.
    """
    placement = placement or Placement()
    imp = imperfections or Imperfections.none()
    rng = np.random.default_rng(seed)
    if stations is None:
        stations = {k: v for k, v in DEFAULT_STATIONS.items() if v in parts}
    missing = set(parts) - set(stations.values())
    if missing:
        raise ValueError(f"no station for parts {sorted(missing)}")
    true_m = measurements or measurements_from_motion(motion)
    if imp.resample:
        dt = 1.0 / imp.rate_hz if imp.rate_hz else len(stations) / FASTRAK_RATE_HZ
        motion = resample_motion(motion, np.arange(motion.t[0], motion.t[-1] + 1e-9, dt))
    tx = transmitter_pose(motion, placement)
    distortion = distortion_field(rng, imp)

    offsets, poses = {}, {}
    for station, part in stations.items():
        truth = part_poses_of(motion, part, placement)
        axes = placement.axes_of(part)
        mount = _small_rotation(rng, imp.reattach_rotation_rad, 1)[0]  # E, unknown to the calibration
        if part == "torso":
            mount = rot_x(placement.torso_tilt_rad) @ mount
        o_true = np.asarray(placement.offsets[part], float)
        o_meas = o_true + rng.normal(0.0, imp.reattach_offset_m, 3) if imp.reattach_offset_m else o_true
        offsets[part] = SensorOffset(axes, o_meas)
        rot = truth.rot @ mount @ axes.T
        pos = truth.pos - apply(truth.rot, o_true)
        pos = apply(tx.rot[0].T, pos - tx.pos[0])
        rot = transpose(tx.rot[0])[None] @ rot
        pos = pos + distortion(pos)
        if imp.position_noise_m:
            pos = pos + rng.normal(0.0, imp.position_noise_m, pos.shape)
        if imp.orientation_noise_rad:
            rot = rot @ _small_rotation(rng, imp.orientation_noise_rad, len(rot))
        poses[station] = Poses(pos, rot)

    torso_station = next(k for k, v in stations.items() if v == "torso") if "torso" in stations.values() else None
    correction = np.eye(3)
    if torso_station is not None:
        a = offsets["torso"].axes
        correction = a @ rot_x(-placement.torso_tilt_rad) @ a.T  # undoes the slope: R_s C A = R_torso
        if imp.upright_calibration:
            n0 = max(1, int(np.searchsorted(motion.t, motion.t[0] + 0.5)))
            correction = upright_correction(poses[torso_station].rot[:n0], a)
    meas = true_m
    if imp.measurement_error_m:
        e = rng.normal(0.0, imp.measurement_error_m, 3)
        meas = Measurements(float(true_m.shoulder_half_width_m + e[0]), float(true_m.upper_arm_m + e[1]),
                            float(true_m.forearm_m + e[2]))
    calibration = Calibration(meas, dict(stations), offsets, correction)
    track = SensorTrack(motion.t.copy(), poses)
    return VirtualCapture(track, calibration, tx, motion)


def _small_rotation(rng: np.random.Generator, sigma_rad: float, n: int) -> np.ndarray:
    """``n`` random rotations with each rotation-vector component ~ N(0, sigma^2)."""
    if not sigma_rad:
        return np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    v = rng.normal(0.0, sigma_rad, (n, 3))
    return axis_angle_matrix(v, np.linalg.norm(v, axis=-1))


def distortion_field(rng: np.random.Generator, imp: Imperfections, k: int = 4):
    """A fixed smooth displacement field of the room, each axis a mean of ``k`` random plane waves, so every
    component stays within +-``distortion_m``."""
    if not imp.distortion_m:
        return lambda p: 0.0
    dirs = normalize(rng.normal(size=(3, k, 3)))
    waves = dirs * (2 * np.pi / imp.distortion_wavelength_m) * rng.uniform(0.7, 1.3, (3, k, 1))
    phase = rng.uniform(0, 2 * np.pi, (3, k))
    amp = imp.distortion_m

    def field_at(p: np.ndarray) -> np.ndarray:
        arg = np.einsum("akd,nd->nak", waves, p) + phase
        return amp * np.sin(arg).mean(axis=-1)

    return field_at


def with_imperfections(**overrides) -> Imperfections:
    """FASTRAK-like defaults with some fields changed, e.g. ``with_imperfections(distortion_m=0)``."""
    return replace(Imperfections(), **overrides)
