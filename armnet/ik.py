"""Two-bone arm geometry: the thesis's IK correction (2.5.2), the exact swivel solve, forearm roll (A.4), mirroring.

All in the (right-arm) torso frame, metres and radians, vectorised over frames. ``shoulder`` may be (3,) or (N,3);
segment lengths a float or (N,) (several arms in one batch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armnet.rotations import cross, cross_safe_axis, dot, norm, normalize, rotate_about

MIRROR = np.diag([-1.0, 1.0, 1.0])  # the torso's YZ plane: x -> -x (2.5.3)
_MIRROR_SIGNS = np.outer(np.diag(MIRROR), np.diag(MIRROR))  # M R M elementwise


def mirror_points(p: np.ndarray) -> np.ndarray:
    """Mirror positions in the torso's YZ plane (left arm <-> right arm); applying it twice is the identity."""
    return np.asarray(p, dtype=float) * np.array([-1.0, 1.0, 1.0])


def mirror_rotations(rot: np.ndarray) -> np.ndarray:
    """Mirror part frames in the YZ plane: ``M R M`` keeps them right-handed with X still to the subject's left
    (as sign flips: ``(M R M)_ij = m_i m_j R_ij``, no matrix products)."""
    return np.asarray(rot, dtype=float) * _MIRROR_SIGNS


@dataclass
class IkCircle:
    """Where the elbow may be: a circle of ``center`` (N,3) and ``radius`` (N,) about ``axis`` (N,3, unit S->H).

    ``hand`` is the reachable hand target (the real one when reachable, else clamped onto the reach sphere)."""

    axis: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    hand: np.ndarray
    reachable: np.ndarray
    upper_arm_angle: np.ndarray  # angle between S->E and S->H, radians (law of cosines)


def ik_circle(shoulder, hand, upper_arm_m, forearm_m, fallback_axis=(0.0, -1.0, 0.0)) -> IkCircle:
    """The law-of-cosines triangle of 2.5.2 with the hand distance clamped into reach (never NaN)."""
    hand = np.asarray(hand, dtype=float)
    shoulder = np.broadcast_to(np.asarray(shoulder, dtype=float), hand.shape)
    sh = hand - shoulder
    dist = norm(sh)
    axis = normalize(sh)
    axis = np.where(dist[..., None] > 1e-12, axis, np.asarray(fallback_axis, dtype=float))
    lo, hi = np.abs(upper_arm_m - forearm_m), upper_arm_m + forearm_m
    reachable = (dist <= hi) & (dist >= lo)
    d = np.clip(dist, np.maximum(lo, 1e-9), hi)
    cos_t = np.clip((d**2 + upper_arm_m**2 - forearm_m**2) / (2.0 * d * upper_arm_m), -1.0, 1.0)
    theta = np.arccos(cos_t)
    center = shoulder + axis * (upper_arm_m * cos_t)[..., None]
    return IkCircle(axis, center, upper_arm_m * np.sin(theta), shoulder + axis * d[..., None], reachable, theta)


def ik_correct(shoulder, elbow_pred, hand, upper_arm_m, forearm_m) -> np.ndarray:
    """The thesis's IK correction (2.5.2): rotate the predicted upper arm S->E_pred about the normal of
    (S->E_pred, S->H) until its angle to S->H is the law-of-cosines angle; returns the elbow (N,3).

    The rotation stays in the plane the network predicted. Where S->E_pred is parallel to S->H the plane is
    undefined and a normal is taken from the torso axes (decision: first of -Z, X not parallel to S->H).
    A hand out of reach is clamped: the arm points straight at it (or folds), never NaN.
    """
    hand = np.asarray(hand, dtype=float)
    shoulder = np.broadcast_to(np.asarray(shoulder, dtype=float), hand.shape)
    c = ik_circle(shoulder, hand, upper_arm_m, forearm_m)
    u = normalize(np.asarray(elbow_pred, dtype=float) - shoulder)
    u = np.where(np.any(u != 0, axis=-1, keepdims=True), u, -c.axis)
    theta_pred = np.arccos(np.clip(dot(u, c.axis), -1.0, 1.0))
    normal = cross_safe_axis(u, c.axis)
    u_new = rotate_about(u, normal, theta_pred - c.upper_arm_angle)
    return shoulder + np.asarray(upper_arm_m, dtype=float)[..., None] * u_new


def place_hand(elbow, hand, forearm_m) -> np.ndarray:
    """The hand at forearm length from the elbow towards the target (equal to the target when reachable)."""
    return elbow + np.asarray(forearm_m, dtype=float)[..., None] * normalize(np.asarray(hand) - elbow)


def forearm_frame(elbow, hand, hand_rot) -> np.ndarray:
    """Lower-arm frame from the hand (A.4): Y along hand->elbow, X from the hand's Z axis, Z = X x Y.

    Decision: the thesis prints ``X_a = Z_h x Y_a``, which gives a left-handed-looking frame rotated 180° about
    the arm for a neutral hand; we use ``X_a = Y_a x Z_h`` so a neutral arm (hanging, palm forward) has the
    torso's axes. Where Z_h is along the forearm, the hand's X axis is used instead.
    """
    y = normalize(np.asarray(elbow) - np.asarray(hand))
    zh, xh = np.asarray(hand_rot)[..., :, 2], np.asarray(hand_rot)[..., :, 0]
    x = cross(y, zh)
    bad = norm(x)[..., None] < 1e-6
    x_alt = xh - dot(xh, y)[..., None] * y
    x = normalize(np.where(bad, x_alt, x))
    return np.stack([x, y, cross(x, y)], axis=-1)


def upper_arm_frame(shoulder, elbow, hand, forearm_rot) -> np.ndarray:
    """Upper-arm frame: Y along elbow->shoulder, X along the elbow hinge axis ((H-E) x (E-S)); for a straight arm
    (no hinge) the forearm's X axis. The thesis predicts no upper-arm roll (2.5.3); this is the natural one."""
    shoulder = np.broadcast_to(np.asarray(shoulder, dtype=float), np.shape(elbow))
    y = normalize(shoulder - elbow)
    x = cross(np.asarray(hand) - elbow, elbow - shoulder)
    bad = norm(x)[..., None] < 1e-6 * dot(elbow - shoulder, elbow - shoulder)[..., None]
    xf = forearm_rot[..., :, 0]
    x = np.where(bad, xf, x)
    x = normalize(x - dot(x, y)[..., None] * y)
    return np.stack([x, y, cross(x, y)], axis=-1)
