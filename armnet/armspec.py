"""Arm specifications: how an upper arm is described to and by a network, named and versioned so a model file
can declare which one it speaks.

Everything is in the right-arm torso frame (X left, Y up, Z forward; left arms are mirrored first), radians and
metres; degrees appear only in the thesis encodings (/360).

Decisions where the thesis is ambiguous (2.5.1, 4.2.3, 5.3.1), tested in tests/test_armspec.py:

* ``thesis-pitch-yaw`` v1 (the thesis's final, translated specification, 5.3.1): the upper arm is the direction
  ``d`` of the elbow from the torso origin O ("the origin is now at the center of the torso").
  Pitch ``alpha = -arccos(-Y . d)`` in [-180°, 0°]: the magnitude is the printed arccos; the sign is negative
  because the thesis builds the elbow by rotating -Y "by alpha about -Z" in MAVERIK's row-vector convention,
  which raises the right arm for negative angles (and its +360 mapping expects negative angles).
  Yaw ``beta`` is the angle of ``d_ref = (d.x, 0, d.z)`` from +X (the printed ``(E.x, 0, E.y)`` is a typo), with
  the printed sign rule: negative where ``X x d_ref`` points along -Y, i.e. for elbows in front of the torso.
  So ``d = (-sin(alpha) cos(beta), -cos(alpha), sin(alpha) sin(beta))``; an arm straight out to the right side
  is (pitch -90°, yaw 180°), straight forward (-90°, -90°), hanging about (-25°, 180°). Mapped into [0°, 360°)
  yaw only wraps at +X (the elbow across to the left side), which a right arm cannot reach — the point of 5.3.1.
  The elbow is on the ray O + t d at upper-arm length from the shoulder (figure 2.18's triangle, generalised to a
  3-D shoulder).
* ``thesis-gathered`` v1 (the data as first gathered, 4.2.3 and figure 4.4: origin at the shoulder, yaw from Z):
  ``d = unit(E - S)``, pitch as above, yaw the angle from +Z towards the right side (-X) about -Y. Figure 2.16's
  example, an arm held straight out to the side, is (pitch -90°, yaw 90°) here. Mapped into [0°, 360°) its yaw
  wraps at +Z (the upper arm straight forward), which a reaching right arm crosses often: the cause of
  experiment 1's error peaks (5.3).
* ``swivel`` v1 (ours, wrap-free): the elbow's swivel angle about the shoulder->hand axis, encoded (cos, sin).
  Zero swivel is "elbow straight down" for a typical right-arm axis ``SWIVEL_POLE`` (right, down, forward),
  carried to every other axis by the minimal rotation from the pole; positive is right-handed about the axis.
  A fixed reference vector would be singular along two axis directions, one of them always within reach; this
  field is smooth everywhere except at ``-SWIVEL_POLE`` (left, up and back, behind the head), which a right hand
  never reaches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from armnet.body import Measurements
from armnet.ik import ik_circle
from armnet.rotations import cross, dot, euler_zyx_from_matrix, normalize

TWO_PI = 2.0 * np.pi
SWIVEL_POLE = normalize(np.array([-0.2, -0.5, 0.85]))  # a typical right-arm shoulder->hand direction
_DOWN = np.array([0.0, -1.0, 0.0])
SWIVEL_POLE_REF = normalize(_DOWN - np.dot(_DOWN, SWIVEL_POLE) * SWIVEL_POLE)  # zero swivel at the pole


# ---- pitch and yaw -------------------------------------------------------------------------------------------

def pitch_yaw_from_elbow(elbow: np.ndarray, origin=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """``thesis-pitch-yaw`` angles (radians) of the elbow seen from ``origin`` (the torso origin)."""
    d = normalize(np.asarray(elbow, dtype=float) - np.asarray(origin, dtype=float))
    pitch = -np.arccos(np.clip(-d[..., 1], -1.0, 1.0))
    yaw = np.arctan2(0.0 - d[..., 2], d[..., 0])  # 0.0 - : no signed zero, the side is +180°
    return pitch, yaw


def direction_from_pitch_yaw(pitch, yaw) -> np.ndarray:
    """Unit direction for ``thesis-pitch-yaw`` angles (inverse of :func:`pitch_yaw_from_elbow`, any 2π multiple)."""
    sp = np.sin(pitch)
    return np.stack([-sp * np.cos(yaw), -np.cos(pitch), sp * np.sin(yaw)], axis=-1)


def elbow_on_ray(direction: np.ndarray, shoulder: np.ndarray, upper_arm_m: float) -> np.ndarray:
    """Figure 2.18: the point along ``direction`` from the torso origin at ``upper_arm_m`` from the shoulder.

    ``|OE| = d.S + sqrt((d.S)^2 - |S|^2 + l_ua^2)``, which is the thesis's ``sqrt(l_ua^2 - (l_s sin θ)^2) +
    l_s cos θ`` for ``S = (-l_s, 0, 0)``. Where the ray misses the sphere it takes the closest approach."""
    d = normalize(direction)
    s = np.asarray(shoulder, dtype=float)
    ds = dot(d, s)
    disc = np.maximum(ds**2 - dot(s, s) + upper_arm_m**2, 0.0)
    return d * np.maximum(ds + np.sqrt(disc), 0.0)[..., None]


def elbow_from_pitch_yaw(pitch, yaw, shoulder, upper_arm_m: float) -> np.ndarray:
    return elbow_on_ray(direction_from_pitch_yaw(pitch, yaw), shoulder, upper_arm_m)


def gathered_pitch_yaw_from_elbow(elbow: np.ndarray, shoulder: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``thesis-gathered`` angles (radians): the upper arm S->E, yaw from +Z towards -X."""
    d = normalize(np.asarray(elbow, dtype=float) - shoulder)
    return -np.arccos(np.clip(-d[..., 1], -1.0, 1.0)), np.arctan2(0.0 - d[..., 0], d[..., 2])


def elbow_from_gathered_pitch_yaw(pitch, yaw, shoulder, upper_arm_m: float) -> np.ndarray:
    sp = np.sin(pitch)
    d = np.stack([sp * np.sin(yaw), -np.cos(pitch), -sp * np.cos(yaw)], axis=-1)
    return np.asarray(shoulder) + upper_arm_m * d


# ---- swivel ---------------------------------------------------------------------------------------------------

def swivel_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zero-swivel direction ``r`` and ``q = axis x r`` (swivel +90°) for unit shoulder->hand axes (N,3).

    ``r`` is ``SWIVEL_POLE_REF`` carried from ``SWIVEL_POLE`` to ``axis`` by the minimal rotation (Rodrigues with
    ``w = pole x axis``), then made exactly normal to the axis."""
    w = cross(SWIVEL_POLE, axis)
    c = dot(SWIVEL_POLE, axis)[..., None]
    wr = cross(w, np.broadcast_to(SWIVEL_POLE_REF, w.shape))
    r = SWIVEL_POLE_REF + wr + cross(w, wr) / np.maximum(1.0 + c, 1e-9)
    r = normalize(r - dot(r, axis)[..., None] * axis)
    return r, cross(axis, r)


def swivel_from_elbow(shoulder, elbow, hand) -> np.ndarray:
    """The elbow's swivel angle (radians) about the shoulder->hand axis (``swivel`` spec)."""
    elbow = np.asarray(elbow, dtype=float)
    s = np.broadcast_to(np.asarray(shoulder, dtype=float), elbow.shape)
    axis = normalize(np.asarray(hand, dtype=float) - s)
    r, q = swivel_basis(axis)
    e = elbow - s
    return np.arctan2(dot(e, q), dot(e, r))


def elbow_from_swivel(shoulder, hand, swivel, upper_arm_m: float, forearm_m: float) -> np.ndarray:
    """The exact two-bone solution: the elbow on the IK circle at ``swivel`` radians (hand clamped into reach)."""
    c = ik_circle(shoulder, hand, upper_arm_m, forearm_m)
    r, q = swivel_basis(c.axis)
    swivel = np.asarray(swivel, dtype=float)[..., None]
    return c.center + c.radius[..., None] * (np.cos(swivel) * r + np.sin(swivel) * q)


# ---- thesis network encodings (2.5.1) --------------------------------------------------------------------------

def hand_euler_deg(hand_rot: np.ndarray) -> np.ndarray:
    """The hand's rotational components (θX, θY, θZ) in [0°, 360°), from ``R = Rz Ry Rx`` (FASTRAK order)."""
    zyx = np.degrees(euler_zyx_from_matrix(hand_rot))
    return np.mod(zyx[..., ::-1], 360.0)


def thesis_inputs(hand_pos: np.ndarray, hand_rot: np.ndarray, measurements: Measurements) -> np.ndarray:
    """The 6 network inputs of 2.5.1: ``H/max/2 + 0.5`` (the printed ``H^s`` formula means ``H/max``) and the
    hand's Euler angles /360, all in [0, 1]. (N,6)."""
    h = np.asarray(hand_pos, dtype=float) / measurements.max_reach_m
    return np.concatenate([h / 2.0 + 0.5, hand_euler_deg(hand_rot) / 360.0], axis=-1)


def angles_to_unit(*angles) -> np.ndarray:
    """Angles (radians) mapped to [0, 360°) and scaled to [0, 1] (the thesis's alpha^n, beta^n), stacked (N,k)."""
    return np.stack([np.mod(a, TWO_PI) / TWO_PI for a in angles], axis=-1)


def unit_to_angles(outputs: np.ndarray) -> np.ndarray:
    """Network outputs in [0, 1] -> angles (radians, in [0, 2π)), ``o * 360°``."""
    return np.asarray(outputs, dtype=float) * TWO_PI


# ---- the registry ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ArmSpec:
    """A named, versioned way to turn an elbow into network targets and network outputs back into an elbow."""

    name: str
    version: int
    n_outputs: int
    encode: Callable[[np.ndarray, np.ndarray, Measurements], np.ndarray]  # (elbow, hand, meas) -> targets (N,k)
    decode: Callable[[np.ndarray, np.ndarray, Measurements], np.ndarray]  # (outputs, hand, meas) -> elbow (N,3)

    @property
    def key(self) -> str:
        return f"{self.name}/v{self.version}"


def _thesis_encode(elbow, hand, m):
    return angles_to_unit(*pitch_yaw_from_elbow(elbow))


def _thesis_decode(out, hand, m):
    a = unit_to_angles(out)
    return elbow_from_pitch_yaw(a[..., 0], a[..., 1], m.shoulder, m.upper_arm_m)


def _gathered_encode(elbow, hand, m):
    return angles_to_unit(*gathered_pitch_yaw_from_elbow(elbow, m.shoulder))


def _gathered_decode(out, hand, m):
    a = unit_to_angles(out)
    return elbow_from_gathered_pitch_yaw(a[..., 0], a[..., 1], m.shoulder, m.upper_arm_m)


def _swivel_encode(elbow, hand, m):
    phi = swivel_from_elbow(m.shoulder, elbow, hand)
    return np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def _swivel_decode(out, hand, m):
    out = np.asarray(out, dtype=float)
    phi = np.arctan2(out[..., 1], out[..., 0])
    return elbow_from_swivel(m.shoulder, hand, phi, m.upper_arm_m, m.forearm_m)


SPECS: dict[str, ArmSpec] = {
    s.key: s
    for s in (
        ArmSpec("thesis-pitch-yaw", 1, 2, _thesis_encode, _thesis_decode),
        ArmSpec("thesis-gathered", 1, 2, _gathered_encode, _gathered_decode),
        ArmSpec("swivel", 1, 2, _swivel_encode, _swivel_decode),
    )
}


def get_spec(name: str, version: int) -> ArmSpec:
    """The specification a model declares; a clear error for one this armnet does not know."""
    key = f"{name}/v{int(version)}"
    if key not in SPECS:
        raise ValueError(f"unknown arm specification {key!r}; this armnet knows {sorted(SPECS)}")
    return SPECS[key]
