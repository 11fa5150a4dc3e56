"""Fit the shipped swivel table (:mod:`armnet.swivel_table`) from motion capture:
``python -m training swivel-table --mocap DIR [--out armnet/data/swivel_table.json]``.

Every frame of every arm (right + mirrored left) adds its ``swivel`` angle, hand roll and wrist bend at its
normalised hand position with a Gaussian kernel (``bandwidth`` in arm lengths) to each grid node, weighted by its
frame time (a 120 Hz file counts no more per second than a 30 Hz one) and by its source (every capture source, with
its own skeleton and hand-bone convention, weighs the same in all); nodes with little data are pulled to the
overall mean by a prior of ``prior_s`` seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from armnet import armspec
from armnet.swivel_table import SwivelTable

AXES = (np.linspace(-0.9, 0.9, 10), np.linspace(-1.0, 0.8, 10), np.linspace(-0.6, 1.0, 9))


def rotation_vector(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices (N,3,3) -> rotation vectors (N,3) radians."""
    from armnet.rotations import quaternion_from_matrix

    q = quaternion_from_matrix(rot)
    s = np.linalg.norm(q[:, 1:], axis=1, keepdims=True)
    return q[:, 1:] * (2 * np.arctan2(s, q[:, :1]) / np.maximum(s, 1e-12))


def arm_samples(arms) -> tuple[np.ndarray, ...]:
    """Normalised hand positions (N,3), swivel and hand roll angles (N,) radians, wrist bends (N,3) (rotation
    vectors in the hand frame after the roll), per-frame weights (N,) s."""
    from armnet.motion import _hand_frame, hand_roll

    ps, sw, ro, ti, wt = [], [], [], [], []
    source_seconds: dict = {}
    for a in arms:  # every capture source (skeleton, hand-bone convention) weighs the same
        src = a.labels.get("source", "")
        source_seconds[src] = source_seconds.get(src, 0.0) + float(a.t[-1] - a.t[0])
    mean_seconds = sum(source_seconds.values()) / max(len(source_seconds), 1)
    source_seconds = {k: v / mean_seconds for k, v in source_seconds.items()}  # weights keep seconds as units
    for a in arms:
        m = a.measurements
        reach = m.upper_arm_m + m.forearm_m
        ps.append((a.hand_pos - a.shoulder) / reach)
        sw.append(armspec.swivel_from_elbow(a.shoulder, a.elbow, a.hand_pos))
        sh = np.broadcast_to(a.shoulder, a.elbow.shape)
        roll = hand_roll(sh, a.elbow, a.hand_pos, a.hand_rot)
        ro.append(roll)
        ti.append(rotation_vector(np.swapaxes(_hand_frame(sh, a.elbow, a.hand_pos, roll), -1, -2) @ a.hand_rot))
        dt = np.diff(a.t, prepend=a.t[0] - (a.t[1] - a.t[0] if len(a.t) > 1 else 1 / 30))
        wt.append(np.clip(dt, 0, 0.1) / source_seconds[a.labels.get("source", "")])
    return tuple(np.concatenate(x) for x in (ps, sw, ro, ti, wt))


def _circular_grid(g, p, angle, w, bandwidth, prior_s):
    """Kernel-weighted mean (cos, sin) x resultant length (G,2), spread (G,) radians, support (G,) s, overall mean."""
    e = np.stack([np.cos(angle), np.sin(angle)], 1) * w[:, None]
    acc, tot = np.zeros((len(g), 2)), np.zeros(len(g))
    for i in range(0, len(p), 20000):
        k = np.exp(-0.5 * np.sum((g[:, None, :] - p[None, i:i + 20000]) ** 2, -1) / bandwidth**2)
        acc += k @ e[i:i + 20000]
        tot += k @ w[i:i + 20000]
    mean_vec = e.sum(0) / w.sum()  # overall mean (cos, sin) x resultant length: the prior
    vec = (acc + prior_s * mean_vec) / (tot + prior_s)[:, None]
    spread = np.sqrt(-2.0 * np.log(np.clip(np.linalg.norm(vec, axis=1), 1e-6, 1.0)))
    return vec, spread, tot, mean_vec


def fit_table(arms, axes=AXES, bandwidth: float = 0.12, prior_s: float = 3.0, meta: dict | None = None) -> SwivelTable:
    """Kernel-weighted circular mean and spread of the swivel and the hand roll on the grid ``axes``."""
    p, s, roll, tilt, w = arm_samples(arms)
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    shape = tuple(len(a) for a in axes)
    vec, spread, tot, mean_vec = _circular_grid(g, p, s, w, bandwidth, prior_s)
    rvec, rspread, _, rmean = _circular_grid(g, p, roll, w, bandwidth, prior_s)
    tilt_acc, tilt_tot = np.zeros((len(g), 3)), np.zeros(len(g))
    for i in range(0, len(p), 20000):
        k = np.exp(-0.5 * np.sum((g[:, None, :] - p[None, i:i + 20000]) ** 2, -1) / bandwidth**2) * w[None, i:i + 20000]
        tilt_acc += k @ tilt[i:i + 20000]
        tilt_tot += k.sum(1)
    tilt_mean = (tilt * w[:, None]).sum(0) / w.sum()
    # how the swivel moves with the roll near each node (people who roll the hand further swivel differently)
    sw_mean, roll_mean = np.arctan2(vec[:, 1], vec[:, 0]), np.arctan2(rvec[:, 1], rvec[:, 0])
    sxy, sxx = np.zeros(len(g)), np.zeros(len(g))
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    for i in range(0, len(p), 5000):
        k = np.exp(-0.5 * np.sum((g[:, None, :] - p[None, i:i + 5000]) ** 2, -1) / bandwidth**2) * w[None, i:i + 5000]
        dr = wrap(roll[None, i:i + 5000] - roll_mean[:, None])
        ds = wrap(s[None, i:i + 5000] - sw_mean[:, None])
        sxy += np.sum(k * dr * ds, 1)
        sxx += np.sum(k * dr * dr, 1)
    slope = sxy / (sxx + prior_s * np.radians(20.0) ** 2)
    tilt_grid = (tilt_acc + prior_s * tilt_mean) / (tilt_tot + prior_s)[:, None]
    deg = lambda v: round(float(np.degrees(np.arctan2(v[1], v[0]))), 2)  # noqa: E731
    info = dict(meta or {}, bandwidth=bandwidth, prior_s=prior_s, seconds=round(float(w.sum()), 1), frames=int(len(p)),
                mean_swivel_deg=deg(mean_vec), mean_roll_deg=deg(rmean),
                mean_tilt_deg=np.round(np.degrees(tilt_mean), 2).tolist(),
                support_s=np.round(tot.reshape(shape), 1).tolist())
    return SwivelTable(tuple(np.asarray(a, float) for a in axes), vec.reshape(shape + (2,)), spread.reshape(shape),
                       rvec.reshape(shape + (2,)), rspread.reshape(shape), tilt_grid.reshape(shape + (3,)),
                       slope.reshape(shape), info)


def main(mocap_dir, out=None, extra_dir=None) -> Path:
    from armnet.swivel_table import default_table_path
    from training import crossval

    arms = crossval.load_arms([mocap_dir, extra_dir])
    performers = sorted({a.labels["performer"] for a in arms})
    table = fit_table(arms, meta={"performers": performers, "files": len({a.labels["file"] for a in arms}),
                                  "command": "python -m training swivel-table --mocap <mocap dir>"})
    out = Path(out) if out else default_table_path()
    out.write_text(json.dumps(table.to_dict(), separators=(",", ":")))
    return out
