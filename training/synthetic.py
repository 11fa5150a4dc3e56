"""Synthetic arms for tests and smoke runs: smooth random reaching with a natural, learnable elbow.

The hand wanders smoothly through the reachable space of a right arm; the elbow hangs down and flares out more as
the hand rises (plus a slow random drift), solved exactly with the lead's IK (:func:`armnet.ik.ik_correct`);
the hand's anatomical frame follows the forearm with a smooth wrist twist and a little flexion.
"""

from __future__ import annotations

import numpy as np

from armnet import ik
from armnet.body import THESIS_USERS, Measurements
from armnet.rotations import axis_angle_matrix, frame_from_axes, normalize

from training.data import Arm


def _smooth(rng: np.random.Generator, t: np.ndarray, n_waves: int = 3, max_hz: float = 0.4) -> np.ndarray:
    """A smooth random signal in about [-1, 1]: a few sinusoids of random frequency and phase."""
    f = rng.uniform(0.05, max_hz, n_waves)
    ph = rng.uniform(0, 2 * np.pi, n_waves)
    a = rng.uniform(0.5, 1.0, n_waves)
    return (a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None])).sum(0) / a.sum()


def synthetic_arm(rng: np.random.Generator, measurements: Measurements | None = None, seconds: float = 20.0,
                  rate_hz: float = 30.0, labels: dict | None = None) -> Arm:
    """One right arm in the torso frame over ``seconds`` at ``rate_hz``."""
    m = measurements or THESIS_USERS["A"]
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    s = m.shoulder
    reach = m.upper_arm_m + m.forearm_m
    # hand direction from the shoulder: mostly forward/down/outward, sometimes up
    elev = 0.2 + 0.9 * _smooth(rng, t)           # radians above "straight forward", about -0.7..1.1
    azim = -0.25 + 0.7 * _smooth(rng, t)         # radians towards the right side (-X) from forward
    ext = 0.65 + 0.27 * _smooth(rng, t)          # share of the full reach
    d = np.stack([-np.sin(azim) * np.cos(elev), np.sin(elev), np.cos(azim) * np.cos(elev)], axis=1)
    hand = s + d * (ext * reach)[:, None]
    up = (hand[:, 1] - s[1]) / reach
    pole = normalize(np.stack([-0.25 - 0.6 * np.clip(up, 0, None) + 0.15 * _smooth(rng, t),
                               -np.ones_like(t), -0.3 + 0.2 * _smooth(rng, t)], axis=1))
    elbow = ik.ik_correct(s, s + m.upper_arm_m * pole, hand, m.upper_arm_m, m.forearm_m)
    forearm = normalize(elbow - hand)            # hand +Y runs up the forearm towards the elbow
    twist = 0.9 * _smooth(rng, t)
    x_hint = np.stack([np.cos(twist), np.zeros_like(t), np.sin(twist)], axis=1)
    rot = frame_from_axes(forearm, x_hint)
    flex = axis_angle_matrix(np.tile([1.0, 0.0, 0.0], (len(t), 1)), 0.25 * _smooth(rng, t))
    rot = rot @ flex
    labels = dict({"source": "synthetic", "side": "right"}, **(labels or {}))
    return Arm(t, hand, rot, elbow, s.copy(), m, labels)


def synthetic_arms(n_arms: int, seed: int = 0, users=("A", "B", "C"), **kw) -> list[Arm]:
    """Several synthetic arms cycling over thesis users (table A.1 measurements)."""
    rng = np.random.default_rng(seed)
    return [synthetic_arm(rng, THESIS_USERS[users[i % len(users)]], labels={"performer": users[i % len(users)],
                                                                            "run": i}, **kw)
            for i in range(n_arms)]
