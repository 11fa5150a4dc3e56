"""From motion to patterns (thesis 4.3): arms in the torso frame, cleaning, augmentation, sets, arrays.

One arm of one take is an :class:`Arm`: consecutive frames of a right arm (left arms mirrored, 2.5.3) in the torso
frame with its true elbow, the shoulder a calibration would give (fixed in the torso frame) and the measurements.
Models see arms only through :func:`armnet.features.encode` and :mod:`armnet.armspec`, the run-time code.

An arm also carries per-frame context (``Arm.context``, name -> (N,3) in its torso frame; ``CONTEXT_KINDS`` says
how each one moves): ``"up"``, the torso's own up (Y) axis at the take's start seen in the current torso frame
(what the live upright calibration gives), ``"up_world"``, the mocap world's up axis seen in the torso frame (the
alternative definition; :func:`with_up` puts it in the ``"up"`` slot), and ``"other_hand"``, the other wrist's
position. Left arms mirror them like everything else.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from armnet import features as feats
from armnet import ik
from armnet.body import Measurements
from armnet.poses import BodyMotion, Poses

# how each per-frame context vector moves when the torso frame moves: "direction" (rotated only, unit length) or
# "point" (rotated and offset, like the hand)
CONTEXT_KINDS = {"up": "direction", "up_world": "direction", "other_hand": "point"}


@dataclass
class Arm:
    """One right arm (or mirrored left arm) over N consecutive frames, torso frame, metres and seconds."""

    t: np.ndarray                # (N,) s
    hand_pos: np.ndarray         # (N,3) wrist
    hand_rot: np.ndarray         # (N,3,3) anatomical hand frame
    elbow: np.ndarray            # (N,3) true elbow
    shoulder: np.ndarray         # (3,) the calibrated (fixed) shoulder
    measurements: Measurements
    labels: dict = field(default_factory=dict)  # performer, group, task, run, side, source, ...
    context: dict = field(default_factory=dict)  # name -> (N,3) per-frame context in the torso frame (CONTEXT_KINDS)

    def __len__(self) -> int:
        return len(self.t)

    def subset(self, index) -> "Arm":
        return replace(self, t=self.t[index], hand_pos=self.hand_pos[index], hand_rot=self.hand_rot[index],
                       elbow=self.elbow[index], context={k: v[index] for k, v in self.context.items()})


def _map_context(arm: Arm, direction=None, point=None) -> dict:
    """The arm's context with ``direction(v)`` applied to its direction vectors and ``point(v)`` to its points
    (None: unchanged)."""
    out = {}
    for k, v in arm.context.items():
        f = direction if CONTEXT_KINDS.get(k, "point") == "direction" else point
        out[k] = v if f is None else f(v)
    return out


def with_up(arm: Arm, up: str = "start") -> Arm:
    """The arm with the ``"up"`` context of definition ``up``: ``"start"`` (the torso's Y axis at the take's start,
    as is) or ``"world"`` (the mocap world's up, ``context["up_world"]``)."""
    if up == "start":
        return arm
    if up != "world":
        raise ValueError(f"up definition {up!r} is not 'start' or 'world'")
    return replace(arm, context=dict(arm.context, up=arm.context["up_world"]))


def _turn_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3,3) taking unit vector ``a`` onto unit vector ``b`` (not antiparallel)."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def with_up_all(arms: list[Arm], up: str = "start", key: str = "performer") -> list[Arm]:
    """Every arm with the ``"up"`` context of definition ``up``: ``"start"`` or ``"world"`` (:func:`with_up`), or
    ``"calibrated"``: the world up with one constant turn per ``key`` value and side (a performer's skeleton),
    the smallest that takes that group's mean world up in the torso frame onto the torso's Y axis (an upright
    calibration that sees the person's typical posture as upright; it removes the skeleton's constant chest
    tilt, which otherwise becomes a source signature, without trusting any one frame); ``"calibrated-take"``: the
    same per take (one session's calibration)."""
    if up == "calibrated-take":
        up, key = "calibrated", "take"
    if up != "calibrated":
        return arms if up == "start" else [with_up(a, up) for a in arms]
    groups: dict = {}
    for a in arms:
        groups.setdefault((a.labels.get(key), a.labels.get("side")), []).append(a.context["up_world"])
    turns = {}
    for g, ups in groups.items():
        mean = np.concatenate(ups).mean(axis=0)
        turns[g] = _turn_onto(mean / np.linalg.norm(mean), np.array([0.0, 1.0, 0.0]))
    return [replace(a, context=dict(a.context, up=a.context["up_world"] @ turns[(a.labels.get(key),
                                                                                   a.labels.get("side"))].T))
            for a in arms]


def arms_from_motion(motion: BodyMotion, labels: dict | None = None, sides=("right", "left")) -> list[Arm]:
    """The arms of a BodyMotion in its torso frame; left arms mirrored into right arms.

    Measurements are what a tape measure would give: median upper-arm and forearm lengths; the shoulder is its
    mean position in the torso frame (the clavicle's motion is invisible to the sensors and stays as error)."""
    arms = []
    rt = np.swapaxes(motion.torso.rot, -1, -2)  # world -> torso frame
    world_up = np.asarray(motion.meta.get("up", (0.0, 1.0, 0.0)), float).reshape(3)
    up_world = rt @ world_up
    up_start = rt @ motion.torso.rot[0][:, 1]
    for side in sides:
        other = "left" if side == "right" else "right"
        other_hand = np.einsum("nij,nj->ni", rt, motion.wrist[other] - motion.torso.pos)
        context = {"up": up_start, "up_world": up_world, "other_hand": other_hand}
        hand = Poses(motion.wrist[side], motion.hand[side].rot).relative_to(motion.torso)
        elbow = Poses(motion.elbow[side], motion.hand[side].rot).relative_to(motion.torso).pos
        shoulder = Poses(motion.shoulder[side], motion.hand[side].rot).relative_to(motion.torso).pos
        pos, rot = hand.pos, hand.rot
        if side == "left":
            pos, rot = ik.mirror_points(pos), ik.mirror_rotations(rot)
            elbow, shoulder = ik.mirror_points(elbow), ik.mirror_points(shoulder)
            context = {k: ik.mirror_points(v) for k, v in context.items()}
        s = shoulder.mean(axis=0)
        m = Measurements(
            shoulder_half_width_m=float(max(-s[0], 0.01)),
            upper_arm_m=float(np.median(np.linalg.norm(motion.elbow[side] - motion.shoulder[side], axis=1))),
            forearm_m=float(np.median(np.linalg.norm(motion.wrist[side] - motion.elbow[side], axis=1))),
            right_shoulder_m=tuple(float(v) for v in s),
        )
        arms.append(Arm(np.asarray(motion.t, float), pos, rot, elbow, s, m, dict(labels or {}, side=side), context))
    return arms


# ------------------------------------------------------------------------------------------------- cleaning 4.3
@dataclass
class CleanReport:
    """How many frames each cleaning rule removed (thesis 4.3.2, 4.3.3)."""

    kept: int = 0
    duplicates: int = 0
    out_of_range: int = 0
    impossible_lengths: int = 0
    not_finite: int = 0

    def add(self, other: "CleanReport") -> None:
        for k in vars(self):
            setattr(self, k, getattr(self, k) + getattr(other, k))

    def as_dict(self) -> dict:
        return dict(vars(self))


def clean_mask(arm: Arm, max_range_m: float = 3.0, length_tol: float = 0.15) -> tuple[np.ndarray, CleanReport]:
    """Frames to keep: drop exact repeats of the previous hand pose (a frozen sensor, 4.3.2), non-finite values,
    hands further than ``max_range_m`` from the torso (out of range, 4.3.3) and frames whose true arm is
    impossible for the measurements (elbow-shoulder or wrist-elbow distance off by more than ``length_tol``
    relative; the shoulder and elbow must also be at most ``l_ua + l_la`` apart from the hand)."""
    n = len(arm)
    rep = CleanReport()
    finite = np.isfinite(arm.hand_pos).all(1) & np.isfinite(arm.hand_rot).all((1, 2)) & np.isfinite(arm.elbow).all(1)
    dup = np.zeros(n, bool)
    if n > 1:
        same = (arm.hand_pos[1:] == arm.hand_pos[:-1]).all(1) & (arm.hand_rot[1:] == arm.hand_rot[:-1]).all((1, 2))
        dup[1:] = same
    far = np.linalg.norm(np.nan_to_num(arm.hand_pos), axis=1) > max_range_m
    m = arm.measurements
    ua = np.linalg.norm(arm.elbow - arm.shoulder, axis=1)
    la = np.linalg.norm(arm.hand_pos - arm.elbow, axis=1)
    sh = np.linalg.norm(arm.hand_pos - arm.shoulder, axis=1)
    bad_len = ((np.abs(ua - m.upper_arm_m) > length_tol * m.upper_arm_m * 2)
               | (np.abs(la - m.forearm_m) > length_tol * m.forearm_m)
               | (sh > (m.upper_arm_m + m.forearm_m) * (1 + length_tol)))
    rep.not_finite = int((~finite).sum())
    rep.duplicates = int((dup & finite).sum())
    rep.out_of_range = int((far & finite & ~dup).sum())
    rep.impossible_lengths = int((bad_len & finite & ~dup & ~far).sum())
    keep = finite & ~dup & ~far & ~bad_len
    rep.kept = int(keep.sum())
    return keep, rep


def clean(arm: Arm) -> tuple[Arm, CleanReport]:
    """The arm without duplicate and anomalous frames (times kept, so velocities stay right)."""
    keep, rep = clean_mask(arm)
    return arm.subset(keep), rep


def cleaned(arms, report: CleanReport | None = None) -> list[Arm]:
    """Each arm cleaned by :func:`clean`, its report added to ``report``; arms left with fewer than two frames dropped."""
    out = []
    for arm in arms:
        arm, rep = clean(arm)
        if report is not None:
            report.add(rep)
        if len(arm) > 1:
            out.append(arm)
    return out


# --------------------------------------------------------------------------------------------- augmentation
def rescale_arm(arm: Arm, upper_arm_m: float, forearm_m: float, shoulder_scale: float = 1.0) -> Arm:
    """The same joint angles on an arm of other proportions: the shoulder moves by ``shoulder_scale`` in the torso
    frame, the upper arm and forearm keep their directions at the new lengths, the hand keeps its rotation."""
    s_new = arm.shoulder * shoulder_scale
    d_ua = arm.elbow - arm.shoulder  # directions from the fixed shoulder the sensors see
    d_la = arm.hand_pos - arm.elbow
    elbow = s_new + d_ua * (upper_arm_m / arm.measurements.upper_arm_m)
    hand = elbow + d_la * (forearm_m / arm.measurements.forearm_m)
    m = Measurements(float(max(-s_new[0], 0.01)), float(upper_arm_m), float(forearm_m), tuple(float(v) for v in s_new))
    # the other arm: the same proportions, its shoulder the mirror image of this one; its hand keeps its
    # direction from its shoulder at the new reach (directions, the up vector among them, are unchanged)
    mirror = np.array([-1.0, 1.0, 1.0])
    f_reach = (upper_arm_m + forearm_m) / (arm.measurements.upper_arm_m + arm.measurements.forearm_m)
    context = _map_context(arm, point=lambda p: s_new * mirror + (p - arm.shoulder * mirror) * f_reach)
    return replace(arm, hand_pos=hand, elbow=elbow, shoulder=s_new, measurements=m,
                   labels=dict(arm.labels, rescaled=True), context=context)


def augment_proportions(arms: list[Arm], copies: int, rng: np.random.Generator, spread: float = 0.12) -> list[Arm]:
    """``copies`` extra versions of each arm with upper arm, forearm and shoulder width scaled independently by
    factors in ``1 +- spread`` (body proportions the data does not have)."""
    out = []
    for arm in arms:
        for _ in range(copies):
            f_ua, f_la, f_s = 1 + rng.uniform(-spread, spread, 3)
            out.append(rescale_arm(arm, arm.measurements.upper_arm_m * f_ua, arm.measurements.forearm_m * f_la, f_s))
    return out


def add_sensor_noise(arm: Arm, rng: np.random.Generator, pos_sd_m: float = 0.003, rot_sd_rad: float = 0.01,
                     offset_sd_m: float = 0.01) -> Arm:
    """Sensor noise and placement error on the hand only (the elbow target stays true): white noise per frame plus
    one constant offset per take (a sensor strapped on slightly differently)."""
    from armnet.rotations import axis_angle_matrix

    n = len(arm)
    pos = arm.hand_pos + rng.normal(0, pos_sd_m, (n, 3)) + rng.normal(0, offset_sd_m, 3)
    axis = rng.normal(size=(n, 3))
    noise = axis_angle_matrix(axis, rng.normal(0, rot_sd_rad, n))
    fixed = axis_angle_matrix(rng.normal(size=3), rng.normal(0, rot_sd_rad * 3))
    return replace(arm, hand_pos=pos, hand_rot=arm.hand_rot @ noise @ fixed, labels=dict(arm.labels, noisy=True))


def _small_rotation(rng: np.random.Generator, sd_rad: float, n: int | None = None) -> np.ndarray:
    """Random rotation(s) about a uniform axis by a normal angle of ``sd_rad`` (3,3) or (n,3,3)."""
    from armnet.rotations import axis_angle_matrix

    size = () if n is None else (n,)
    return axis_angle_matrix(rng.normal(size=size + (3,)), rng.normal(0, sd_rad, size))


def remount(arm: Arm, rng: np.random.Generator, hand_rot_sd_deg: float = 8.0, hand_offset_sd_m: float = 0.015,
            torso_rot_sd_deg: float = 5.0, torso_offset_sd_m: float = 0.02) -> Arm:
    """The arm as a re-attached pair of sensors would report it (one draw per take): the hand sensor's frame
    turned by a random rotation and its wrist estimate shifted in the hand frame (the target elbow stays); the
    torso sensor's frame turned and moved, which moves everything in the torso frame (hand, elbow, and the
    calibrated shoulder with it)."""
    r_h = _small_rotation(rng, np.radians(hand_rot_sd_deg))
    hand_pos = arm.hand_pos + arm.hand_rot @ rng.normal(0, hand_offset_sd_m, 3)
    hand_rot = arm.hand_rot @ r_h
    r_t, o_t = _small_rotation(rng, np.radians(torso_rot_sd_deg)), rng.normal(0, torso_offset_sd_m, 3)
    to_t = lambda p: (np.asarray(p) - o_t) @ r_t  # noqa: E731  (R^T (p - o) for row vectors)
    s_new = to_t(arm.shoulder)
    m = replace(arm.measurements, shoulder_half_width_m=float(max(-s_new[0], 0.01)),
                right_shoulder_m=tuple(float(v) for v in s_new))
    context = _map_context(arm, direction=lambda v: v @ r_t, point=to_t)  # the torso turn moves them too
    return replace(arm, hand_pos=to_t(hand_pos), hand_rot=np.einsum("ji,njk->nik", r_t, hand_rot),
                   elbow=to_t(arm.elbow), shoulder=s_new, measurements=m, labels=dict(arm.labels, remounted=True),
                   context=context)


def tilt_up(arm: Arm, rng: np.random.Generator, sd_deg: float = 5.0) -> Arm:
    """The arm's ``"up"`` context tilted by one constant random rotation (uniform axis, normal angle of ``sd_deg``
    sd) for the whole take: a re-calibration's error in the room's vertical (nothing else moves)."""
    r = _small_rotation(rng, np.radians(sd_deg))
    return replace(arm, context=dict(arm.context, up=arm.context["up"] @ r), labels=dict(arm.labels, up_tilted=True))


def room_error(arm: Arm, rng: np.random.Generator, drift_m: float = 0.02, pos_sd_m: float = 0.0008,
               rot_sd_deg: float = 0.15, drift_rot_deg: float = 1.0, period_s: float = 4.0) -> Arm:
    """FASTRAK errors on the hand: a smooth position drift within about ``drift_m`` (the thesis's +-2 cm
    in-room error, varying as the hand moves through the field) and ``drift_rot_deg`` of slow rotation drift,
    plus the manual's white noise (0.08 cm RMS position, 0.15 deg RMS orientation). The target elbow stays."""
    from armnet.rotations import axis_angle_matrix

    n, t = len(arm), arm.t - arm.t[0]
    f = rng.uniform(0.5, 2.0, (3, 3)) / period_s   # three slow sinusoids per axis
    ph = rng.uniform(0, 2 * np.pi, (3, 3))
    wave = np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]).mean(2)  # (n,3) in about [-1, 1]
    pos = arm.hand_pos + drift_m * wave + rng.normal(0, pos_sd_m, (n, 3))
    drift = axis_angle_matrix(wave, np.radians(drift_rot_deg) * np.linalg.norm(wave, axis=1))
    rot = arm.hand_rot @ drift @ _small_rotation(rng, np.radians(rot_sd_deg), n)
    return replace(arm, hand_pos=pos, hand_rot=rot, labels=dict(arm.labels, room_error=True))


def resample(arm: Arm, rng: np.random.Generator, rate_hz: tuple[float, float] = (30.0, 120.0),
             drop_share: float = 0.03, jitter: float = 0.1) -> Arm:
    """The arm as a tracker of another rate would see it: frames at a random rate in ``rate_hz`` with timing
    jitter (a share ``jitter`` of the frame time), interpolated (positions linearly, rotations linearly then
    made orthonormal), and a share ``drop_share`` of the samples dropped (their times missing)."""
    from armnet.rotations import orthonormalize

    if len(arm) < 2:
        return arm
    rate = float(rng.uniform(*rate_hz))
    t_new = np.arange(arm.t[0], arm.t[-1], 1.0 / rate)
    t_new = np.clip(t_new + rng.uniform(-jitter, jitter, len(t_new)) / rate, arm.t[0], arm.t[-1])
    t_new = np.sort(t_new)
    t_new[0] = arm.t[0]  # the copy starts with its original (same one-second blocks for the split)
    keep = rng.random(len(t_new)) >= drop_share
    keep[0] = True
    t_new = t_new[keep]
    pos = feats.sample_at(arm.t, arm.hand_pos, t_new)
    elbow = feats.sample_at(arm.t, arm.elbow, t_new)
    rot = orthonormalize(feats.sample_at(arm.t, arm.hand_rot.reshape(-1, 9), t_new).reshape(-1, 3, 3))
    context = {}
    for k, v in arm.context.items():
        v = feats.sample_at(arm.t, v, t_new)
        if CONTEXT_KINDS.get(k) == "direction":
            v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        context[k] = v
    return replace(arm, t=t_new, hand_pos=pos, hand_rot=rot, elbow=elbow,
                   labels=dict(arm.labels, rate_hz=round(rate, 1)), context=context)


def calibrate_mount(arm: Arm, seconds: float | None = None, wrist: bool = False) -> Arm:
    """The arm with its hand sensor's mounting measured from its own frames (all, or the first ``seconds``) and
    removed (:mod:`armnet.mount_calibration`): what a session's self-calibration gives the network. ``wrist``
    also moves the wrist estimate along the calibrated forearm by the measured shift (the target elbow stays)."""
    from armnet import mount_calibration

    m = arm.measurements
    mount, shift = mount_calibration.estimate_mount(arm.hand_pos, arm.hand_rot, m.shoulder, m.upper_arm_m,
                                                    m.forearm_m, arm.t, seconds)
    rot = mount_calibration.calibrate_rotations(arm.hand_rot, mount)
    pos = arm.hand_pos + shift * rot[:, :, 1] if wrist else arm.hand_pos
    return replace(arm, hand_pos=pos, hand_rot=rot, labels=dict(arm.labels, mount_calibrated=True))


def session_arms(arms: list[Arm], spec: dict, rng: np.random.Generator) -> list[Arm]:
    """Every arm as one recording session would give it, for evaluation (held-out takes) and training alike:
    ``spec["remount"]`` (a dict of :func:`remount` arguments, ``{}`` its defaults) re-attaches the sensors, one
    draw per take; ``spec["calibrate"]`` (True: the whole take; a number: its first seconds) then measures and
    removes the hand sensor's mounting (:func:`calibrate_mount`), with ``spec["calibrate_wrist"]`` also the
    wrist estimate's shift along the forearm."""
    out = list(arms)
    if spec.get("remount") is not None:
        out = [remount(a, rng, **spec["remount"]) for a in out]
    cal = spec.get("calibrate")
    if cal:
        out = [calibrate_mount(a, None if cal is True else float(cal), bool(spec.get("calibrate_wrist")))
               for a in out]
    return out


def augment(arms: list[Arm], spec: dict, rng: np.random.Generator) -> list[Arm]:
    """Augmented copies of ``arms`` for ``spec`` (training.pipeline's ``augment`` dict): ``proportions`` and
    ``noise`` copies as before; ``sensors`` copies, each remounted (:func:`remount`), with room error
    (:func:`room_error`), at another frame rate with dropped samples (:func:`resample`) and with other bone
    proportions: the parts of that chain named in ``sensors_parts`` (default all of them), the hand sensor turned
    by ``hand_rot_sd_deg`` (default :func:`remount`'s 8 degrees) and its wrist estimate moved by ``hand_offset_sd_m``
    (default :func:`remount`'s 1.5 cm; a model for wrist-pivot calibrated sessions needs less). ``calibrate``: every
    copy then goes through :func:`calibrate_mount` (a model trained on self-calibrated arms; ``"wrist"``: the
    wrist estimate too)."""
    out = []
    if spec.get("proportions"):
        out += augment_proportions(arms, int(spec["proportions"]), rng)
    for _ in range(int(spec.get("noise") or 0)):
        out += [add_sensor_noise(a, rng) for a in arms]
    parts = set(spec.get("sensors_parts", ("mount", "room", "rate", "proportions")))
    # up_tilt_deg: each sensors copy's up context also tilted by one constant random rotation (tilt_up)
    for _ in range(int(spec.get("sensors") or 0)):
        for a in arms:
            if "proportions" in parts:
                f_ua, f_la, f_s = 1 + rng.uniform(-0.12, 0.12, 3)
                a = rescale_arm(a, a.measurements.upper_arm_m * f_ua, a.measurements.forearm_m * f_la, f_s)
            if "mount" in parts:
                a = remount(a, rng, **{k: float(spec[k]) for k in ("hand_rot_sd_deg", "hand_offset_sd_m")
                                       if spec.get(k) is not None})
            if "room" in parts:
                a = room_error(a, rng)
            if "rate" in parts:
                a = resample(a, rng)
            if spec.get("up_tilt_deg") and "up" in a.context:
                a = tilt_up(a, rng, float(spec["up_tilt_deg"]))
            out.append(a)
    if spec.get("calibrate"):
        out = [calibrate_mount(a, wrist=spec["calibrate"] == "wrist") for a in out]
    return out


# ----------------------------------------------------------------------------------------------------- sets
def cut_to(arms: list[Arm], n_frames: int, rng: np.random.Generator) -> list[Arm]:
    """Cut a multi-user/multi-task set down to about ``n_frames`` (4.2.3 'cut down in size'): every arm keeps the
    same share of its frames, as one contiguous stretch at a random place (so velocities stay meaningful)."""
    total = sum(len(a) for a in arms)
    if total <= n_frames:
        return arms
    share = n_frames / total
    out = []
    for a in arms:
        k = max(int(round(len(a) * share)), 2)
        start = int(rng.integers(0, len(a) - k + 1))
        out.append(a.subset(slice(start, start + k)))
    return out


@dataclass
class Patterns:
    """Training patterns: inputs ``x`` (N,D) float32, targets ``y`` (N,K) float32, loss weights ``w`` (N,) and the
    ``block`` (N,) each pattern belongs to (about one second of one arm) for leakage-free splits."""

    x: np.ndarray
    y: np.ndarray
    w: np.ndarray
    block: np.ndarray

    def __len__(self) -> int:
        return len(self.x)

    def take(self, index) -> "Patterns":
        return Patterns(self.x[index], self.y[index], self.w[index], self.block[index])

    @staticmethod
    def concat(parts: list["Patterns"]) -> "Patterns":
        return Patterns(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("x", "y", "w", "block")))


def arm_patterns(arm: Arm, layout: tuple[str, int, dict], spec, block_s: float = 1.0, block_base: int = 0) -> Patterns:
    """Inputs through :func:`armnet.features.encode` (the run-time code) and targets through the arm
    specification's ``encode`` for every frame of one arm. Swivel-type targets are weighted by the IK circle's
    radius (a swivel error of δ moves the elbow by about radius·δ), thesis targets equally (SSE, 3.5)."""
    x = feats.encode(*layout, arm.hand_pos, arm.hand_rot, arm.measurements, arm.t, context=arm.context)
    y = np.asarray(spec.encode(arm.elbow, arm.hand_pos, arm.measurements), np.float32)
    if spec.name == "swivel":
        m = arm.measurements
        w = ik.ik_circle(m.shoulder, arm.hand_pos, m.upper_arm_m, m.forearm_m).radius / m.upper_arm_m
    else:
        w = np.ones(len(arm))
    block = block_base + np.floor((arm.t - arm.t[0]) / block_s).astype(np.int64)
    return Patterns(x.astype(np.float32), y, w.astype(np.float32), block)


def patterns(arms: list[Arm], layout: tuple[str, int, dict], spec) -> Patterns:
    """All patterns of several arms, blocks numbered apart per arm. Augmented copies carry their original's
    ``labels["origin"]`` and get its block numbers, so they land on the same side of a training/validation split."""
    return Patterns.concat([arm_patterns(a, layout, spec, block_base=int(a.labels.get("origin", i)) * 1_000_000)
                            for i, a in enumerate(arms)])


def split_train_val(p: Patterns, val_share: float, rng: np.random.Generator) -> tuple[Patterns, Patterns]:
    """The thesis's 90/10 training/validation split (``val_share`` 0.1) with no shared patterns: whole one-second
    blocks go to validation, so near-identical neighbouring frames do not straddle the two sets."""
    blocks = np.unique(p.block)
    val_blocks = blocks[rng.random(len(blocks)) < val_share]
    is_val = np.isin(p.block, val_blocks)
    return p.take(~is_val), p.take(is_val)


def shuffled(p: Patterns, rng: np.random.Generator) -> Patterns:
    """Randomised order (4.3.5)."""
    return p.take(rng.permutation(len(p)))


def n_frames(arms: list[Arm]) -> int:
    return int(sum(len(a) for a in arms))
