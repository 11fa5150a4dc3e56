"""How each capture source's hand frames sit on the forearm, and what the hand-mounting self-calibration does.

Needs ARMNET_MOCAP_DIR (and ARMNET_MOCAP_EXTRA_DIR for the third source); a few seconds, no training. Per source
(the first folder: bandai, cmu_daz, cmu_asf), over every arm (right + mirrored left) of every file:

- ``hand_forearm_offset_deg_<source>``: the median over takes of the angle between the hand frame's +Y and the
  take's mean wrist->elbow direction (hand axes): 0 when a source's hand frame has +Y along the forearm on average;
- ``hand_forearm_offset_calibrated_deg_<source>``: the same after :mod:`armnet.mount_calibration` removed the
  mounting it measured from the take (``training.data.calibrate_mount``);
- ``hand_forearm_offset_remounted_deg_<source>`` / ``..._remounted_calibrated_...``: the same with the sensors
  re-attached per take (``training.data.remount``, seeded);
- ``elbow_err_cm_rigid_wrist_<source>``: the elbow with no network, the calibrated hand's +Y taken as the forearm
  (the elbow point the calibration fitted, put on the IK circle): what the hand alone says on that source.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def forearm_offset_deg(arm) -> float:
    """Angle (degrees) between the hand's +Y and the take's mean forearm direction in hand axes."""
    from armnet.rotations import normalize

    fa = normalize(arm.elbow - arm.hand_pos)
    mean = normalize(np.einsum("nji,nj->ni", arm.hand_rot, fa).mean(axis=0))
    return float(np.degrees(np.arccos(np.clip(mean[1], -1.0, 1.0))))


def rigid_wrist_errors(arm) -> np.ndarray:
    """Per-frame elbow error (m) of the calibrated elbow point in the hand frame, on the IK circle."""
    from armnet import ik, mount_calibration

    m = arm.measurements
    v = mount_calibration.elbow_in_hand(arm.hand_pos, arm.hand_rot, m.shoulder, m.upper_arm_m, m.forearm_m)
    guess = arm.hand_pos + np.einsum("nij,j->ni", arm.hand_rot, v)
    elbow = ik.ik_correct(m.shoulder, guess, arm.hand_pos, m.upper_arm_m, m.forearm_m)
    return np.linalg.norm(elbow - arm.elbow, axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    ap.add_argument("--mocap-extra", default=os.environ.get("ARMNET_MOCAP_EXTRA_DIR"))
    args = ap.parse_args(argv)
    if not args.mocap:
        print("bench_mounting: skipped (set ARMNET_MOCAP_DIR)", file=sys.stderr)
        return 0
    from training import crossval, data

    arms = crossval.load_arms([args.mocap, args.mocap_extra])
    rng = np.random.default_rng(0)
    rows: dict[str, list] = {}
    for arm in arms:
        moved = data.remount(arm, rng)
        rows.setdefault(arm.labels["source"], []).append((
            forearm_offset_deg(arm), forearm_offset_deg(data.calibrate_mount(arm)), forearm_offset_deg(moved),
            forearm_offset_deg(data.calibrate_mount(moved)), rigid_wrist_errors(arm)))
    for source, r in sorted(rows.items()):
        for k, name in enumerate(("", "_calibrated", "_remounted", "_remounted_calibrated")):
            print(f"hand_forearm_offset{name}_deg_{source}={np.median([x[k] for x in r]):.1f}")
        print(f"elbow_err_cm_rigid_wrist_{source}={100 * np.concatenate([x[4] for x in r]).mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
