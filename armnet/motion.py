"""Procedural seated upper-body motion for the thesis's tasks (4.2): ``rand``, ``rot`` and ``highrot``.

Plausible, not measured: it feeds the emulator, the demo and tests, never accuracy figures.

World frame: Y up, metres; the subject sits facing +Z with the point between the shoulders above the world origin.
At rest the torso's anatomical frame (X left, Y up, Z forward) equals the world's axes.

How a frame is made (``_Arm.state``), vectorised over frames, for each arm in its own right-arm torso space (the
left arm mirrored in X, ``armnet.ik``):

- the wrist follows minimum-jerk reaches between key poses (``_min_jerk``); key wrists are solved so the hand's
  working point (palm centre, or the top of a held cylinder) lands exactly on its target;
- the elbow lies on the IK circle of the shoulder->wrist axis (``armnet.ik.ik_circle``, exact segment lengths) at
  a swivel angle ``alpha`` from "elbow down" (``_swivel_basis``), positive outwards (elbow flaring away from the
  body). ``alpha`` is people's: the mean swivel at that hand position in real motion capture (the
  shipped table, ``armnet.swivel_table``), plus a per-user offset within people's spread and smooth per-run
  noise, and is pushed further out where the elbow would enter the trunk (``_trunk_depth``); a reach's hand roll
  and wrist bend come from the same table; the wrist never folds the elbow shut (``_unfold``);
- the hand frame is the forearm frame (Y from wrist to elbow) rolled by the pronation angle ``psi`` about the
  forearm: ``psi = 0`` is thumb-up with the palm (+Z of the hand) facing the elbow's hinge axis, positive pronates;
- a held cylinder is kept upright when picked up and upside down at the sphere by the roll plus a wrist bend of
  at most 50° (``_solve_keys``);
- the torso leans and twists towards far targets about a hip pivot, with slow sway; the head looks at the next
  target, turning to it in a 0.35 s minimum-jerk shift as the hand sets off.

Per-user style (bias, gains, speed) is seeded from the measurements, so one user's runs share a style; ``seed``
varies the run (target order, timing, noise). ``task_scene`` gives the scene geometry as plain data and the motion's
``meta["events"]`` the contacts found in the generated motion (which sphere vanished when).
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass

import numpy as np

from armnet.armspec import swivel_basis
from armnet.body import Measurements
from armnet.ik import ik_circle, mirror_points, mirror_rotations
from armnet.poses import BodyMotion, Poses
from armnet.rotations import apply, axis_angle_matrix, normalize, rot_x, rot_y, rot_z, transpose

TASKS = ("rand", "rot", "highrot")
SIDES = ("right", "left")
RAND_DURATION_S = 60.0  # thesis 4.2.1: one minute
ROT_PASSES = 4  # thesis 4.2.2: right to left, back, and twice more

SPHERE_SPACING_M = 0.15  # for an arm of REFERENCE_REACH_M; scaled with the user's reach
REFERENCE_REACH_M = 0.6  # about the mean upper arm + forearm of table A.1
SPHERE_RADIUS_M = 0.05
HAND_CONTACT_M = 0.03  # how far the palm centre may be from a sphere's surface to touch it
CYLINDER_RADIUS_M = 0.035
CYLINDER_HEIGHT_M = 0.16
TARGET_SPHERE_RADIUS_M = 0.03
TOUCH_TOLERANCE_M = 0.01
STYLUS_RELEASE_AFTER_S = 0.1  # the emulated subject lets go of the stylus switch this long after a touch
HIGHROT_RAISE_M = 1.0  # as printed in 4.2.2; clamped to what a seated user can reach (see task_scene)

NECK_M = np.array([0.0, 0.2, 0.0])  # head centre above the torso origin, torso axes
HIP_DROP_FRACTION = 0.85  # hip pivot below the shoulders, as a fraction of arm length


@dataclass(frozen=True)
class Style:
    """A user's way of moving (seeded from the measurements): where in people's swivel distribution this user's
    elbows sit (``swivel_z``, standard deviations), speed factor, grip roll, lean gain."""

    swivel_z: float
    speed: float
    grip_psi_deg: float
    lean_gain: float


def user_style(user: Measurements) -> Style:
    key = json.dumps(user.to_dict(), sort_keys=True).encode()
    rng = np.random.default_rng(zlib.crc32(key))
    n = rng.standard_normal(7)
    return Style(swivel_z=float(np.clip(n[0], -2.0, 2.0)), speed=float(np.exp(0.12 * n[4])),
                 grip_psi_deg=-15.0 + 8.0 * n[5], lean_gain=1.0 + 0.2 * n[6])


# ---------------------------------------------------------------------------------------------------- scene


def _reach(user: Measurements) -> float:
    return user.upper_arm_m + user.forearm_m


def torso_rest_origin(user: Measurements) -> np.ndarray:
    """The point between the shoulders when sitting upright (world, metres): seat 0.46 m plus trunk."""
    return np.array([0.0, 0.46 + HIP_DROP_FRACTION * _reach(user), 0.0])


def _lap_rest(user: Measurements, side: str) -> np.ndarray:
    """Wrist resting on the thigh (world)."""
    L = _reach(user)
    p = np.array([-(user.shoulder_half_width_m - 0.03), -0.68 * L, 0.36 * L])
    return torso_rest_origin(user) + (p if side == "right" else mirror_points(p))


def _calibration_pose(user: Measurements, side: str) -> np.ndarray:
    """Thesis 4.2.3: upper arm at the side, forearm pointing forwards (the wrist, world)."""
    p = user.shoulder + np.array([0.0, -user.upper_arm_m, user.forearm_m])
    return torso_rest_origin(user) + (p if side == "right" else mirror_points(p))


def _sphere_grid(user: Measurements) -> np.ndarray:
    """Grid of spheres within reach of either seated shoulder, outside the body (torso rest frame)."""
    L, hw = _reach(user), user.shoulder_half_width_m
    step = SPHERE_SPACING_M * L / REFERENCE_REACH_M  # a similar number of spheres for every arm length
    ax = np.arange(-8, 9) * step
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    shoulder = np.where(g[:, :1] < 0, user.shoulder, mirror_points(user.shoulder))
    d = np.linalg.norm(g - shoulder, axis=1)
    in_reach = (d >= 0.4 * L) & (d <= 0.85 * L)
    in_front = (g[:, 2] >= 0.15) | ((np.abs(g[:, 0]) >= hw + 0.15) & (g[:, 2] >= -0.1))
    above_lap = (g[:, 1] >= -0.48 * L) | (g[:, 2] >= 0.8 * L)
    return g[in_reach & in_front & above_lap]


def _rot_layout(user: Measurements, task: str, hand: str = "right") -> tuple[np.ndarray, np.ndarray]:
    """Five cylinder centres (from the working hand's side across) and the target sphere, torso rest frame;
    laid out for the right hand and mirrored for the left."""
    L, hw = _reach(user), user.shoulder_half_width_m
    spacing = 0.2 * L
    y = -0.22 * L
    z = 0.55 * L
    sphere = np.array([-0.5 * hw, y - 0.25 * L, 0.42 * L])
    if task == "highrot":
        # 1 m as printed is out of every seated participant's reach; raise the objects to 0.55 arm lengths above
        # the shoulders instead (decision): within reach, and the hands work above the head as 4.2.2 describes.
        y_top = 0.55 * L
        raise_m = min(HIGHROT_RAISE_M, y_top - y)
        y += raise_m
        sphere = sphere + np.array([0.0, raise_m, 0.0])
        z = 0.4 * L
        spacing = 0.17 * L
    xs = (np.arange(5) - 2) * spacing - 0.25 * hw
    cylinders = np.stack([xs, np.full(5, y), np.full(5, z)], axis=1)
    if hand == "left":
        return mirror_points(cylinders), mirror_points(sphere)
    return cylinders, sphere


def task_scene(task: str, user: Measurements, hand: str = "right") -> dict:
    """The task's objects as plain data (JSON-able), world frame (Y up, metres), for the Blender add-on.
    ``hand`` is the hand doing a rot task (the layout is mirrored for the left)."""
    _check_task(task)
    if hand not in SIDES:
        raise ValueError(f"hand must be one of {SIDES}, got {hand!r}")
    origin = torso_rest_origin(user)
    scene = {
        "task": task,
        "frame": "world: Y up, subject seated facing +Z, metres",
        "torso_rest_origin": origin.tolist(),
        "user": user.to_dict(),
        "rest_wrist": {side: _lap_rest(user, side).tolist() for side in SIDES},
    }
    if task == "rand":
        scene["spheres"] = {"centers": (_sphere_grid(user) + origin).tolist(), "radius": SPHERE_RADIUS_M}
    else:
        cylinders, sphere = _rot_layout(user, task, hand)
        scene["hand"] = hand
        scene["cylinders"] = {"centers": (cylinders + origin).tolist(), "radius": CYLINDER_RADIUS_M,
                              "height": CYLINDER_HEIGHT_M,
                              "order": "index 0 is nearest the working hand's side (the right-most for the right)"}
        scene["target_sphere"] = {"center": (sphere + origin).tolist(), "radius": TARGET_SPHERE_RADIUS_M}
    return scene


def _check_task(task: str) -> None:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}: expected one of {', '.join(TASKS)}")


# ---------------------------------------------------------------------------------------------------- arm model

# working points in the hand frame (metres): the palm centre, and the far end of a held cylinder's axis
PALM_OFFSET = np.array([0.0, -0.085, 0.03])
GRIP_CENTER = PALM_OFFSET + np.array([0.0, 0.0, CYLINDER_RADIUS_M])
WRIST_BEND_MAX = np.radians(50.0)  # combined flexion/deviation the hand may bend at the wrist
CYLINDER_TOP = GRIP_CENTER + np.array([-CYLINDER_HEIGHT_M / 2, 0.0, 0.0])  # the thumb side (-X) is the top


def _swivel_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zero-swivel direction ``r`` ("elbow down", the ``swivel`` arm specification's) and the outward direction
    ``q`` for right-arm shoulder->wrist axes: this model's swivel ``alpha`` is the specification's, negated."""
    r, q = swivel_basis(axis)
    return r, -q


SWIVEL_USER_SHARE = 0.3  # how far (in the table's spread) one user's elbows sit from people's mean swivel


def swivel_alpha(hand_rel_shoulder: np.ndarray, psi: np.ndarray, style: Style, L: float) -> np.ndarray:
    """Elbow swivel (radians) for a right-arm hand position relative to the shoulder (torso axes), before noise:
    people's mean swivel at that hand position (the shipped table fitted from motion capture,
    :mod:`armnet.swivel_table`) and this user's offset of ``swivel_z`` x ``SWIVEL_USER_SHARE`` spreads. ``psi``
    (the hand roll) is not used: in people the swivel hardly moves with the roll at a given hand position (the
    table's ``roll_slope`` is about 0)."""
    from armnet.swivel_table import default_table

    mean, spread = default_table().lookup(np.asarray(hand_rel_shoulder) / L)
    alpha = -mean + SWIVEL_USER_SHARE * style.swivel_z * spread  # this model's alpha is the spec's, negated
    return np.clip(alpha, np.radians(-15.0), np.radians(85.0))


class _Arm:
    """One arm's pose from (torso, wrist target, pronation, time), in world coordinates."""

    def __init__(self, user: Measurements, side: str, style: Style, rng: np.random.Generator):
        self.user, self.side, self.style = user, side, style
        self.noise_phase = rng.uniform(0, 2 * np.pi, 4)
        self.noise_deg = 4.0

    def _noise(self, t):
        """Smooth swivel noise (radians): slow sinusoids with this run's phases, within ``noise_deg``."""
        f = np.array([0.17, 0.29, 0.43, 0.71])
        return np.radians(self.noise_deg) * np.mean(np.sin(2 * np.pi * f * np.asarray(t)[..., None]
                                                            + self.noise_phase), axis=-1)

    def _to_right_space(self, torso: Poses, v: np.ndarray, point: bool = True) -> np.ndarray:
        v = apply(transpose(torso.rot), v - torso.pos if point else v)
        return mirror_points(v) if self.side == "left" else v

    def _right_space(self, t, torso: Poses, wrist_world, psi, smooth_n: int = 0):
        """Shoulder, elbow, clamped wrist in the right-arm torso frame. ``smooth_n`` > 1: the swivel of a time
        series is averaged over that many frames after the trunk push, whose three steps can jitter from frame
        to frame where the elbow grazes the trunk with the arm folded."""
        m = self.user
        w = self._to_right_space(torso, wrist_world)
        s = np.broadcast_to(m.shoulder, w.shape)
        w = _unfold(s, w, m.upper_arm_m, m.forearm_m)
        c = ik_circle(s, w, m.upper_arm_m, m.forearm_m)
        alpha = swivel_alpha(c.hand - s, psi, self.style, m.upper_arm_m + m.forearm_m) + self._noise(t)
        r, q = _swivel_basis(c.axis)

        def place(a):
            return c.center + c.radius[..., None] * (np.cos(a)[..., None] * r + np.sin(a)[..., None] * q)

        for _ in range(3):  # flare the elbow out of the trunk (continuous in the pose, so the motion stays smooth)
            alpha = alpha + TRUNK_PUSH * _trunk_depth(place(alpha), m.shoulder_half_width_m)
        if smooth_n > 1 and np.ndim(alpha) == 1 and len(alpha) > smooth_n:
            padded = np.pad(alpha, (smooth_n // 2, smooth_n - 1 - smooth_n // 2), mode="edge")
            alpha = np.convolve(padded, np.full(smooth_n, 1.0 / smooth_n), mode="valid")
        return s, place(alpha), c.hand

    def psi_for_thumb(self, t, torso: Poses, wrist_world, psi, thumb_world) -> np.ndarray:
        """The roll (radians, in (-pi, pi]) that points the thumb side (a held cylinder's top) as close as possible
        to ``thumb_world`` with the arm where ``psi`` puts it."""
        s, elbow, hand = self._right_space(t, torso, wrist_world, psi)
        y, n = _forearm_axes(s, elbow, hand)
        d = self._to_right_space(torso, thumb_world, point=False)
        return np.arctan2(np.sum(n * d, axis=-1), -np.sum(np.cross(y, n) * d, axis=-1))

    def tilt_for_thumb(self, t, torso: Poses, wrist_world, psi, thumb_world) -> np.ndarray:
        """The wrist bend (rotation vector in the hand frame, at most ``WRIST_BEND_MAX``) that brings the thumb side
        the rest of the way to ``thumb_world`` after the roll."""
        s, elbow, hand = self._right_space(t, torso, wrist_world, psi)
        r0 = _hand_frame(s, elbow, hand, psi)
        cur = -r0[..., :, 0]
        d = normalize(self._to_right_space(torso, thumb_world, point=False))
        axis = np.cross(cur, d)
        angle = np.arctan2(np.linalg.norm(axis, axis=-1), np.sum(cur * d, axis=-1))
        world = normalize(axis) * np.minimum(angle, WRIST_BEND_MAX)[..., None]
        return apply(transpose(r0), world)

    def state(self, t, torso: Poses, wrist_world, psi, tilt=None):
        """-> shoulder, elbow, wrist (N,3) and hand rotation (N,3,3), world. The wrist is clamped into reach;
        ``tilt`` (N,3) bends the hand at the wrist (rotation vector in the hand frame)."""
        rate_hz = 1.0 / np.median(np.diff(t)) if np.ndim(t) == 1 and len(t) > 1 else 0.0
        s, elbow, hand = self._right_space(t, torso, wrist_world, psi, smooth_n=int(round(0.06 * rate_hz)))
        hand_rot = _hand_frame(s, elbow, hand, psi)
        if tilt is not None:
            tilt = np.asarray(tilt, dtype=float)
            hand_rot = hand_rot @ axis_angle_matrix(tilt, np.linalg.norm(tilt, axis=-1))
        if self.side == "left":
            s, elbow, hand = mirror_points(s), mirror_points(elbow), mirror_points(hand)
            hand_rot = mirror_rotations(hand_rot)
        to_world = lambda p: apply(torso.rot, p) + torso.pos  # noqa: E731
        return to_world(s), to_world(elbow), to_world(hand), torso.rot @ hand_rot


ELBOW_BEND_MIN = np.radians(20.0)  # the smallest angle between upper arm and forearm (a fully flexed elbow)


def _unfold(shoulder, wrist, upper_arm_m: float, forearm_m: float) -> np.ndarray:
    """Wrists kept at least as far from the shoulder as a fully flexed elbow allows (``ELBOW_BEND_MIN``): a
    straight path between two targets on either side of the shoulder would otherwise fold the arm shut."""
    d_min = np.sqrt(upper_arm_m**2 + forearm_m**2 - 2 * upper_arm_m * forearm_m * np.cos(ELBOW_BEND_MIN))
    v = wrist - shoulder
    d = np.linalg.norm(v, axis=-1, keepdims=True)
    return shoulder + v * np.maximum(d, d_min) / np.maximum(d, 1e-9)


TRUNK_PUSH = np.radians(70.0)  # swivel added per unit of trunk penetration


def _trunk_depth(elbow: np.ndarray, shoulder_half_width_m: float) -> np.ndarray:
    """How deep (0 outside, 1 on the axis) an elbow (right-arm torso frame) sits in the trunk, an elliptic
    cylinder below the shoulders, widened by the elbow's own radius."""
    a = 0.75 * shoulder_half_width_m + 0.04
    b = 0.13
    e = np.asarray(elbow)
    rho = np.hypot(e[..., 0] / a, (e[..., 2] + 0.02) / b)
    below = np.clip(-e[..., 1] / 0.08, 0.0, 1.0)  # fades in over the first 8 cm below the shoulder line
    return np.maximum(1.0 - rho, 0.0) * below


HINGE_FALLBACK = normalize(np.array([0.0, 1.0, 1.0]))


def _forearm_axes(shoulder, elbow, hand) -> tuple[np.ndarray, np.ndarray]:
    """Right arm: ``y`` from the wrist to the elbow, ``n`` the elbow hinge axis ``(H-E) x (E-S)`` made normal to it.

    A straight arm has no hinge; a small ``y x (0,1,1)`` term (the hinge a hanging or forward-pointing arm bends
    about: +X) is blended in, negligible for a bent arm and continuous as the arm straightens. It is degenerate
    only for a forearm pointing down and back, which the tasks never produce."""
    y = normalize(elbow - hand)
    ua = np.linalg.norm(elbow - shoulder, axis=-1, keepdims=True)
    fa = np.linalg.norm(hand - elbow, axis=-1, keepdims=True)
    hinge = np.cross(hand - elbow, elbow - shoulder) + 0.02 * ua * fa * np.cross(y, HINGE_FALLBACK)
    n = normalize(hinge - np.sum(hinge * y, axis=-1, keepdims=True) * y)
    return y, n


def _hand_frame(shoulder, elbow, hand, psi) -> np.ndarray:
    """Right-arm hand frame: Y from the wrist to the elbow, Z (palm) along the elbow hinge axis rolled by ``psi``
    (positive pronates), X = Y x Z (the little-finger side; the thumb is at -X)."""
    y, n = _forearm_axes(shoulder, elbow, hand)
    z = np.cos(psi)[..., None] * n + np.sin(psi)[..., None] * np.cross(y, n)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def hand_roll(shoulder, elbow, hand, hand_rot) -> np.ndarray:
    """The roll ``psi`` (radians) of right-arm hand frames about the forearm, as :func:`_hand_frame` defines it: the
    angle of the palm normal (+Z), made normal to the forearm, from the elbow's hinge axis (positive pronates)."""
    y, n = _forearm_axes(shoulder, elbow, hand)
    z = np.asarray(hand_rot)[..., :, 2]
    z = normalize(z - np.sum(z * y, axis=-1, keepdims=True) * y)
    return np.arctan2(np.sum(np.cross(n, z) * y, axis=-1), np.sum(n * z, axis=-1))


# ---------------------------------------------------------------------------------------------------- torso


class _Torso:
    """Seated torso: lean/twist about a hip pivot towards the active targets, plus slow sway."""

    def __init__(self, user: Measurements, rng: np.random.Generator, style: Style):
        self.user, self.style = user, style
        self.origin = torso_rest_origin(user)
        self.hip = self.origin - np.array([0.0, HIP_DROP_FRACTION * _reach(user), 0.0])
        self.sway_phases = rng.uniform(0, 2 * np.pi, (3, 3))

    def lean_for_target(self, target_world: np.ndarray, side: str) -> np.ndarray:
        """(forward, twist, side) lean angles, radians, that help a hand reach ``target_world``."""
        L = _reach(self.user)
        p = np.atleast_2d(target_world) - self.origin
        shoulder = self.user.shoulder if side == "right" else mirror_points(self.user.shoulder)
        d = np.linalg.norm(p - shoulder, axis=-1)
        far = np.clip((d - 0.6 * L) / (0.3 * L), 0.0, 1.0)
        g = self.style.lean_gain
        forward = np.radians(10.0) * g * far * np.clip(p[:, 2] / (0.5 * L), 0.0, 1.0)
        twist = np.radians(12.0) * g * far * np.clip(p[:, 0] / L, -1.0, 1.0)
        lateral = np.radians(5.0) * g * far * np.clip(p[:, 0] / L, -1.0, 1.0)
        return np.stack([forward, twist, lateral], axis=-1)

    def poses(self, t, lean: np.ndarray) -> Poses:
        t = np.asarray(t, dtype=float)
        f = np.array([0.11, 0.23, 0.37])
        sway = np.radians(1.2) * np.mean(np.sin(2 * np.pi * f * t[..., None, None] + self.sway_phases), axis=-1)
        a = lean + sway  # (N,3): forward about X, twist about Y, lateral about Z
        rot = rot_y(a[:, 1]) @ rot_x(a[:, 0]) @ rot_z(-a[:, 2])
        pos = self.hip + apply(rot, np.broadcast_to(self.origin - self.hip, (len(t), 3)))
        return Poses(pos, rot)


# ---------------------------------------------------------------------------------------------------- schedules


@dataclass
class _Key:
    """A key pose of one arm: at time ``t`` the hand point ``offset`` (hand frame) is at ``target`` (world),
    with pronation ``psi`` (radians). ``event`` names what happens there, ``obj`` which object."""

    t: float
    target: np.ndarray
    offset: np.ndarray
    psi: float
    event: str = ""
    obj: int = -1
    thumb: np.ndarray | None = None  # world direction for the thumb side: psi then picks the branch, dev is added
    dev: float = 0.0
    rel: int | None = None  # psi is relative to the solved psi of key ``rel``
    tilt: np.ndarray | None = None  # wrist bend (rotation vector, hand frame) of a key without a thumb direction


def _reach_time(a, b, style: Style, rng) -> float:
    d = float(np.linalg.norm(np.asarray(a) - np.asarray(b)))
    return (0.35 + 1.1 * d) / style.speed * float(np.exp(0.1 * rng.standard_normal()))


def _start_keys(user, side) -> list[_Key]:
    return [_Key(0.0, _calibration_pose(user, side), np.zeros(3), np.radians(-90.0), "start"),
            _Key(0.6, _calibration_pose(user, side), np.zeros(3), np.radians(-90.0))]


def _rand_keys(user, side, style, rng, duration_s, centers) -> list[_Key]:
    """Reach from sphere to sphere on this hand's side, preferring near, unvisited ones; a sphere brushed on the
    way counts as visited."""
    keys = _start_keys(user, side)
    mine = np.flatnonzero(centers[:, 0] < 0) if side == "right" else np.flatnonzero(centers[:, 0] >= 0)
    visited = np.zeros(len(centers), dtype=bool)
    pos, t = keys[-1].target + 0.0, keys[-1].t
    while t < duration_s:
        cand = mine[~visited[mine]]
        if len(cand) == 0:
            cand = mine
        d = np.linalg.norm(centers[cand] - pos, axis=1)
        near = cand[np.argsort(d)[: min(4, len(cand))]]
        pick = int(near[rng.integers(len(near))])
        target = centers[pick]
        t += _reach_time(pos, target, style, rng)
        psi, tilt = _people_hand(user, side, target, rng)
        keys.append(_Key(t, target, PALM_OFFSET, psi, "reach", pick, tilt=tilt))
        t += rng.uniform(0.08, 0.25)
        keys.append(_Key(t, target, PALM_OFFSET, psi, tilt=tilt))
        seg = _segment_distance(centers, pos, target)
        visited |= seg <= SPHERE_RADIUS_M + HAND_CONTACT_M * 0.5
        visited[pick] = True
        pos = target
    return keys


ROLL_USER_SHARE = 0.7  # how widely (in the table's spread) the hand roll of one reach scatters about people's mean


def _people_hand(user, side, target_world, rng) -> tuple[float, np.ndarray]:
    """Hand roll (radians) and wrist bend (rotation vector, hand frame) for a reach to ``target_world``: people's
    mean roll at that hand position (the shipped table, :mod:`armnet.swivel_table`) plus a random
    ``ROLL_USER_SHARE`` of its spread, and people's mean wrist bend there."""
    from armnet.swivel_table import default_table

    rel = np.asarray(target_world, float) - torso_rest_origin(user)
    rel = rel if side == "right" else mirror_points(rel)
    p = (rel - user.shoulder) / _reach(user)
    mean, spread = default_table().lookup_roll(p)
    return float(mean + ROLL_USER_SHARE * spread * rng.standard_normal()), default_table().lookup_tilt(p)


def _segment_distance(points, a, b) -> np.ndarray:
    ab = b - a
    s = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * ab), axis=1)


def _rot_keys(user, side, style, rng, scene, passes: int) -> list[_Key]:
    """Pick up each cylinder, turn it over (psi + 180°) and touch its top onto the sphere; right to left, then
    back, ``passes`` times, resting on the lap between passes."""
    cylinders = np.asarray(scene["cylinders"]["centers"])
    sphere = np.asarray(scene["target_sphere"]["center"])
    up = np.array([0.0, 1.0, 0.0])
    top_target = sphere + up * TARGET_SPHERE_RADIUS_M
    lap = _lap_rest(user, side)
    keys = _start_keys(user, side)
    t, pos = keys[-1].t, keys[-1].target
    grip = np.radians(style.grip_psi_deg)
    rest_psi = np.radians(80.0)
    t += 1.0
    keys.append(_Key(t, lap, np.zeros(3), rest_psi, "rest"))
    pos = lap
    for p in range(passes):
        order = range(5) if p % 2 == 0 else range(4, -1, -1)
        t += rng.uniform(0.6, 1.0)
        keys.append(_Key(t, lap, np.zeros(3), rest_psi, "reset"))
        for i in order:
            c = cylinders[i]
            t += _reach_time(pos, c, style, rng) + 0.15
            keys.append(_Key(t, c, GRIP_CENTER, grip, "grasp", i, thumb=up, dev=np.radians(rng.normal(0.0, 6.0))))
            grasp = len(keys) - 1
            t += rng.uniform(0.2, 0.35)
            keys.append(_Key(t, c, GRIP_CENTER, 0.0, rel=grasp))
            t += 0.35 / style.speed
            keys.append(_Key(t, c + 0.06 * up, GRIP_CENTER, np.radians(40.0), rel=grasp))
            t += _reach_time(c, sphere, style, rng) + 0.5
            keys.append(_Key(t, top_target + 0.06 * up, CYLINDER_TOP, grip + np.pi, thumb=-up,
                             dev=np.radians(rng.normal(0.0, 5.0))))
            t += 0.35 / style.speed
            keys.append(_Key(t, top_target, CYLINDER_TOP, 0.0, "touch", i, rel=len(keys) - 1))
            t += rng.uniform(0.1, 0.2)
            keys.append(_Key(t, top_target, CYLINDER_TOP, 0.0, rel=len(keys) - 1))
            pos = sphere
        t += _reach_time(pos, lap, style, rng)
        keys.append(_Key(t, lap, np.zeros(3), rest_psi, "rest"))
        pos = lap
        t += rng.uniform(0.8, 1.2)
        keys.append(_Key(t, lap, np.zeros(3), rest_psi))
    return keys


def _idle_keys(user, side, rng, duration_s) -> list[_Key]:
    """The free hand resting on the lap, shifting a little every few seconds."""
    keys = _start_keys(user, side)
    t = keys[-1].t + 1.2
    lap = _lap_rest(user, side)
    psi = np.radians(80.0)
    while True:
        keys.append(_Key(t, lap + rng.normal(0.0, 0.015, 3), np.zeros(3), psi + np.radians(rng.normal(0, 8))))
        if t >= duration_s:
            return keys
        t += rng.uniform(2.0, 5.0)


# ---------------------------------------------------------------------------------------------------- assembly


def _min_jerk(t: np.ndarray, key_t: np.ndarray, key_v: np.ndarray) -> np.ndarray:
    """Piecewise minimum-jerk interpolation through keys (zero velocity and acceleration at every key)."""
    key_v = np.asarray(key_v, dtype=float)
    i = np.clip(np.searchsorted(key_t, t, side="right") - 1, 0, len(key_t) - 2)
    span = np.maximum(key_t[i + 1] - key_t[i], 1e-9)
    s = np.clip((t - key_t[i]) / span, 0.0, 1.0)
    blend = s**3 * (10 - 15 * s + 6 * s**2)
    shape = (-1,) + (1,) * (key_v.ndim - 1)
    return key_v[i] + blend.reshape(shape) * (key_v[i + 1] - key_v[i])


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _solve_keys(arm: _Arm, torso: _Torso, keys: list[_Key], lean_at) -> tuple[np.ndarray, np.ndarray]:
    """Wrist positions (world) and rolls (radians) that put each key's hand point on its target with its thumb
    where asked (fixed-point iteration; the elbow, hence the roll, depends on the wrist and back)."""
    kt = np.array([k.t for k in keys])
    target = np.array([k.target for k in keys])
    offset = np.array([side_offset(k.offset, arm.side) for k in keys])
    nominal = np.array([k.psi for k in keys])
    thumbed = np.array([k.thumb is not None for k in keys])
    thumb = np.array([k.thumb if k.thumb is not None else np.zeros(3) for k in keys])
    dev = np.array([k.dev for k in keys])
    rel = [(i, k.rel) for i, k in enumerate(keys) if k.rel is not None]
    tp = torso.poses(kt, lean_at(kt))
    wrist, psi = target.copy(), nominal.copy()
    tilt = np.array([k.tilt if k.tilt is not None else np.zeros(3) for k in keys], dtype=float)
    for _ in range(15):
        if thumbed.any():
            best = arm.psi_for_thumb(kt, tp, wrist, psi, thumb)
            psi = np.where(thumbed, nominal + _wrap(best - nominal) + dev, psi)
            bend = arm.tilt_for_thumb(kt, tp, wrist, psi, thumb)
            tilt = np.where(thumbed[:, None], bend, tilt)
        for i, j in rel:  # keys are in time order, so a key's reference is solved before it
            psi[i] = psi[j] + nominal[i]
            tilt[i] = tilt[j]
        _, _, w, rot = arm.state(kt, tp, wrist, psi, tilt)
        wrist = wrist + (target - (w + apply(rot, offset)))
    return wrist, psi, tilt


GAZE_SHIFT_S = 0.35  # how long the eyes and head take to move to the next target


def _gaze(t, targets_t, targets) -> np.ndarray:
    """Look-at point (N,3): the target of the next key, the head turning to it over ``GAZE_SHIFT_S`` (minimum
    jerk) as the previous key is left, i.e. ahead of the hand."""
    change = np.flatnonzero(np.any(np.diff(targets, axis=0) != 0, axis=1)) + 1  # keys with a new target
    if not len(change):
        return np.broadcast_to(targets[0], (len(t), 3)).copy()
    start = targets_t[change - 1]
    span = np.minimum(GAZE_SHIFT_S, 0.9 * np.diff(np.append(start, np.inf)))
    previous = np.concatenate([targets[:1], targets[change[:-1]]])
    key_t = np.concatenate([[min(t[0], start[0]) - 1.0], np.stack([start, start + span], axis=1).ravel()])
    key_v = np.concatenate([targets[:1], np.stack([previous, targets[change]], axis=1).reshape(-1, 3)])
    return _min_jerk(t, key_t, key_v)


HEAD_MAX_DEG_S = 360.0  # the head turns at most this fast about each axis (fast human head turns: 300-400 deg/s)


def _rate_limited(x: np.ndarray, max_step: float) -> np.ndarray:
    """``x`` (N,) followed with steps of at most ``max_step``: no sample-to-sample jump."""
    out = np.empty_like(x)
    out[0] = x[0]
    for i in range(1, len(x)):
        out[i] = out[i - 1] + min(max(x[i] - out[i - 1], -max_step), max_step)
    return out


def _head_poses(torso: Poses, gaze_point: np.ndarray, rate_hz: float) -> Poses:
    """The head at the neck, turned (yaw, then pitch, torso axes) 80 % of the way to the gaze point within its
    range, never faster than ``HEAD_MAX_DEG_S``: a gaze that switches between the hands' targets, or passes
    beside the head, turns the head smoothly instead of flipping it."""
    pos = torso.pos + apply(torso.rot, np.broadcast_to(NECK_M, torso.pos.shape))
    d = apply(transpose(torso.rot), gaze_point - pos)
    yaw = np.clip(0.8 * np.arctan2(d[:, 0], d[:, 2]), -np.radians(60), np.radians(60))
    pitch = np.clip(0.8 * np.arctan2(-d[:, 1], np.hypot(d[:, 0], d[:, 2])), -np.radians(35), np.radians(50))
    step = np.radians(HEAD_MAX_DEG_S) / rate_hz
    return Poses(pos, torso.rot @ rot_y(_rate_limited(yaw, step)) @ rot_x(_rate_limited(pitch, step)))


def task_motion(task: str, user: Measurements, seed: int = 0, duration_s: float | None = None,
                rate_hz: float = 120.0, active: str = "right") -> BodyMotion:
    """Seated upper-body motion performing ``task`` (``rand``, ``rot``, ``highrot``), world frame (Y up).

    ``duration_s`` None: the whole task (one minute of ``rand``; four passes of ``rot``/``highrot``); shorter cuts
    it, longer repeats ``rot`` passes. ``active`` is the hand that does a rot task (``right`` or ``left``); both
    hands work in ``rand``. Contacts are in ``meta["events"]`` and the scene in ``meta["scene"]``.
    """
    _check_task(task)
    if active not in SIDES:
        raise ValueError(f"active hand must be one of {SIDES}, got {active!r}")
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    if duration_s is not None and not duration_s > 0:
        raise ValueError(f"duration_s must be positive (or None for the whole task), got {duration_s}")
    rng = np.random.default_rng(seed)
    style = user_style(user)
    scene = task_scene(task, user, active)
    torso_model = _Torso(user, rng, style)
    arms = {side: _Arm(user, side, style, rng) for side in SIDES}

    if task == "rand":
        centers = np.asarray(scene["spheres"]["centers"])
        total = RAND_DURATION_S if duration_s is None else float(duration_s)
        keys = {side: _rand_keys(user, side, style, rng, total, centers) for side in SIDES}
    else:
        passes = ROT_PASSES
        keys = {active: _rot_keys(user, active, style, rng, scene, passes)}
        full = keys[active][-1].t
        if duration_s is not None and duration_s > full:
            passes = int(np.ceil(ROT_PASSES * duration_s / full))
            keys[active] = _rot_keys(user, active, style, np.random.default_rng(seed), scene, passes)
        total = keys[active][-1].t if duration_s is None else float(duration_s)
        idle = "left" if active == "right" else "right"
        keys[idle] = _idle_keys(user, idle, rng, total)

    n = int(np.floor(total * rate_hz)) + 1
    t = np.arange(n) / rate_hz

    # torso lean: each arm's lean towards its key targets, interpolated like the reaches, summed
    def lean_at(tt):
        out = np.zeros((len(np.atleast_1d(tt)), 3))
        for side, ks in keys.items():
            kt = np.array([k.t for k in ks])
            kv = torso_model.lean_for_target(np.array([k.target for k in ks]), side)
            out += _min_jerk(np.atleast_1d(tt), kt, kv)
        return out

    torso = torso_model.poses(t, lean_at(t))
    shoulder, elbow, wrist, hand = {}, {}, {}, {}
    for side, ks in keys.items():
        kt = np.array([k.t for k in ks])
        kw, kpsi, ktilt = _solve_keys(arms[side], torso_model, ks, lean_at)
        s, e, w, r = arms[side].state(t, torso, _min_jerk(t, kt, kw), _min_jerk(t, kt, kpsi), _min_jerk(t, kt, ktilt))
        shoulder[side], elbow[side], wrist[side], hand[side] = s, e, w, Poses(w, r)

    # the head looks at the newest target of the working hand(s)
    gaze_keys = sorted(keys["right"] + keys["left"], key=lambda k: k.t) if task == "rand" else keys[active]
    gaze = _gaze(t, np.array([k.t for k in gaze_keys]), np.array([k.target for k in gaze_keys]))
    head = _head_poses(torso, gaze, rate_hz)

    motion = BodyMotion(t=t, torso=torso, head=head, shoulder=shoulder, elbow=elbow, wrist=wrist, hand=hand)
    events = (_rand_events(motion, np.asarray(scene["spheres"]["centers"])) if task == "rand"
              else _rot_events(motion, keys[active], active, scene))
    motion.meta = {"generator": "armnet.motion", "version": 1, "task": task, "seed": int(seed),
                   "user": user.to_dict(), "rate_hz": float(rate_hz), "active": active if task != "rand" else "both",
                   "scene": scene, "events": events}
    return motion


# ---------------------------------------------------------------------------------------------------- contacts


def side_offset(offset: np.ndarray, side: str) -> np.ndarray:
    """A right-hand-frame point for ``side``: the left hand's frame is the mirror image, its thumb side is +X."""
    return np.asarray(offset, dtype=float) * ([-1.0, 1.0, 1.0] if side == "left" else 1.0)


def thumb_axis(motion: BodyMotion, side: str) -> np.ndarray:
    """World direction of the thumb side of the hand (a held cylinder's top), (N,3)."""
    return motion.hand[side].rot[:, :, 0] * (1.0 if side == "left" else -1.0)


def palm_points(motion: BodyMotion, side: str, offset=PALM_OFFSET) -> np.ndarray:
    """A point fixed in the hand frame (default the palm centre; given for the right hand), world, (N,3)."""
    h = motion.hand[side]
    return h.pos + apply(h.rot, np.broadcast_to(side_offset(offset, side), h.pos.shape))


def _rand_events(motion: BodyMotion, centers: np.ndarray) -> list[dict]:
    """Each sphere vanishes at the first frame a palm comes within touching distance."""
    first = np.full(len(centers), np.iinfo(np.int64).max)
    who = np.empty(len(centers), dtype=object)
    for side in SIDES:
        palm = palm_points(motion, side)
        d = np.linalg.norm(palm[:, None, :] - centers[None, :, :], axis=-1)
        hit = d <= SPHERE_RADIUS_M + HAND_CONTACT_M
        f = np.where(hit.any(axis=0), hit.argmax(axis=0), np.iinfo(np.int64).max)
        better = f < first
        first[better], who[better] = f[better], side
    events = [{"t": float(motion.t[f]), "frame": int(f), "kind": "vanish", "object": int(i), "hand": who[i]}
              for i, f in enumerate(first) if f < len(motion.t)]
    return sorted(events, key=lambda e: (e["frame"], e["object"]))


def stylus_held(motion: BodyMotion, t: np.ndarray, release_after_s: float = STYLUS_RELEASE_AFTER_S) -> np.ndarray:
    """The emulated subject's stylus switch at times ``t`` (seconds, the motion's clock), 0/1 (N,): held down from
    each grasp of a rot task until ``release_after_s`` after that cylinder's touch onto the sphere (or the next
    grasp), so an emulated session grasps with the stylus as a person would. Never pressed in the rand task."""
    t = np.asarray(t, float)
    held = np.zeros(len(t), np.int8)
    events = motion.meta.get("events", [])
    grasps = [e for e in events if e["kind"] == "grasp"]
    for k, g in enumerate(grasps):
        end = grasps[k + 1]["t"] if k + 1 < len(grasps) else np.inf
        touch = next((e["t"] for e in events if e["kind"] == "touch" and e["object"] == g["object"]
                      and g["t"] < e["t"] < end), None)
        end = min(end, touch + release_after_s) if touch is not None else end
        held[(t >= g["t"]) & (t < end)] = 1
    return held


def _rot_events(motion: BodyMotion, keys: list[_Key], side: str, scene: dict) -> list[dict]:
    """Grasps (grip centre at the cylinder), touches (the turned cylinder's top on the sphere: it vanishes) and
    resets, found in the motion around each planned key."""
    cylinders = np.asarray(scene["cylinders"]["centers"])
    sphere = np.asarray(scene["target_sphere"]["center"])
    grip = palm_points(motion, side, GRIP_CENTER)
    top = palm_points(motion, side, CYLINDER_TOP)
    events = []
    for k in keys:
        if not k.event or k.t > motion.t[-1]:
            continue
        window = np.flatnonzero(np.abs(motion.t - k.t) <= 0.3)
        if k.event == "grasp":
            d = np.linalg.norm(grip[window] - cylinders[k.obj], axis=1)
            ok = d <= CYLINDER_RADIUS_M
        elif k.event == "touch":
            d = np.linalg.norm(top[window] - sphere, axis=1)
            ok = d <= TARGET_SPHERE_RADIUS_M + TOUCH_TOLERANCE_M
        elif k.event == "reset":
            events.append({"t": float(k.t), "frame": int(motion.t.searchsorted(k.t)), "kind": "reset",
                           "object": -1, "hand": side})
            continue
        else:
            continue
        if k.event == "grasp":  # the hand closes on arrival
            ok = ok & (window == window[np.argmin(np.abs(motion.t[window] - k.t))])
        if ok.any():
            f = int(window[np.argmax(ok)])
            events.append({"t": float(motion.t[f]), "frame": f, "kind": k.event, "object": k.obj, "hand": side})
    return events


PIVOT_FLEXION_DEG = 45.0     # the emulated wrist pivot: hand flexion/extension amplitude
PIVOT_DEVIATION_DEG = 20.0   # radial/ulnar deviation amplitude
PIVOT_PRONATION_DEG = 8.0    # a little forearm roll, which a resting forearm still allows


def wrist_pivot_motion(user: Measurements, side: str = "right", seed: int = 0, duration_s: float = 8.0,
                       rate_hz: float = 120.0, centre_offset_m: float = 0.005,
                       forearm_drift_m: float = 0.002) -> BodyMotion:
    """The calibration motion of :mod:`armnet.wrist_pivot`: seated, the ``side`` forearm resting still and its hand
    waving about the wrist (flexion, deviation and a little roll, sums of slow sines), everything else at rest
    (the first frame of the rand task). Not an ideal pivot, as no wrist is: the hand turns about a centre
    ``centre_offset_m`` from the hand frame's origin (the wrist the calibration means; a random direction in hand
    axes, fixed per ``seed``), and the forearm drifts by up to ``forearm_drift_m`` per axis.
    ``meta["pivot_centre_in_hand_m"]`` is that centre in hand axes. Every wave repeats over 8 s, so an emulator
    looping an 8 s motion has no jump."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    if not (duration_s > 0 and rate_hz > 0):
        raise ValueError("wrist_pivot_motion: duration_s and rate_hz must be positive")
    rest = task_motion("rand", user, seed=seed, duration_s=0.1, rate_hz=rate_hz)
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    n = len(t)

    def still(x: np.ndarray) -> np.ndarray:
        return np.repeat(x[:1], n, axis=0)

    def waves(amplitude_deg: float, freqs_hz) -> np.ndarray:
        phase = rng.uniform(0, 2 * np.pi, len(freqs_hz))
        out = sum(np.sin(2 * np.pi * f * t + p) for f, p in zip(freqs_hz, phase, strict=True)) / len(freqs_hz)
        return np.radians(amplitude_deg) * out * np.sqrt(2.0)

    flex = waves(PIVOT_FLEXION_DEG, (0.5, 0.875))  # multiples of 1/8 Hz
    dev = waves(PIVOT_DEVIATION_DEG, (0.375, 0.625))
    pron = waves(PIVOT_PRONATION_DEG, (0.25, 0.375))
    hand0 = rest.hand[side].rot[0]
    turn = rot_x(flex) @ rot_z(dev) @ rot_y(pron)  # hand axes: X across the palm, Y along the forearm, Z its normal
    hand_rot = hand0[None] @ turn
    offset = normalize(rng.normal(size=3)) * centre_offset_m
    drift = np.stack([np.sin(2 * np.pi * 0.125 * (k + 1) * t + rng.uniform(0, 2 * np.pi)) for k in range(3)], -1)
    centre = rest.wrist[side][0] - apply(hand0, offset) + forearm_drift_m * drift
    wrist = centre + apply(hand_rot, offset)
    hand = {k: Poses(still(v.pos), still(v.rot)) for k, v in rest.hand.items()}
    hand[side] = Poses(wrist, hand_rot)
    elbow = {k: still(v) + (forearm_drift_m * drift if k == side else 0.0) for k, v in rest.elbow.items()}
    wrists = {k: still(v) for k, v in rest.wrist.items()}
    wrists[side] = wrist
    meta = {k: v for k, v in rest.meta.items() if k not in ("events", "scene")}
    meta.update(task="wrist_pivot", side=side, pivot_centre_in_hand_m=(-offset).tolist())
    return BodyMotion(t, Poses(still(rest.torso.pos), still(rest.torso.rot)),
                      Poses(still(rest.head.pos), still(rest.head.rot)),
                      {k: still(v) for k, v in rest.shoulder.items()}, elbow, wrists, hand, meta)


MOTIONS = TASKS + ("wrist_pivot",)  # what the emulated subject can do: the thesis's tasks and the wrist pivot


def subject_motion(name: str, user: Measurements, seed: int = 0, duration_s: float | None = None) -> BodyMotion:
    """The emulated subject doing ``name`` (one of :data:`MOTIONS`): a task (:func:`task_motion`) or the right
    hand's wrist pivot (:func:`wrist_pivot_motion`, 8 s unless ``duration_s``)."""
    if name == "wrist_pivot":
        return wrist_pivot_motion(user, "right", seed=seed, duration_s=duration_s or 8.0)
    return task_motion(name, user, seed=seed, duration_s=duration_s)
