"""The wrist pivot (:mod:`armnet.wrist_pivot`): how close to the wrist a few seconds of pivot motion put a hand
sensor that was strapped on again, over emulated sessions. No mocap, no training; a few seconds.

Each session (seeds 0..N-1, both hands): the emulated subject's :func:`armnet.motion.wrist_pivot_motion` (8 s, a
pivot 5 mm off the anatomical wrist, the forearm drifting 2 mm: no wrist is an ideal ball joint), through
:func:`armnet.virtual_sensors.sensor_track` with the FASTRAK's noise and the sensor re-attached (3 deg, and the
calibration's offset off by ``--reattach-cm`` per axis, default 1.5 cm: ``training.data.remount``'s hand offset).
Printed, cm, the mean distance from the true wrist over the session's samples:

- ``wrist_offset_err_cm_reattached_<median|p95>``: with the re-attached calibration's offset;
- ``wrist_pivot_err_cm_<median|p95>``: with the offset the pivot fitted where the room's smooth distortion (the
  thesis's +-2 cm, ``armnet.virtual_sensors.distortion_field``) bends the samples, measured on the undistorted ones;
- ``wrist_pivot_err_cm_ideal_room_median``: the same fit without the distortion;
- ``wrist_pivot_refused``: sessions whose motion the fit refused (0 expected).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def session(seed: int, side: str, reattach_m: float) -> tuple[float, float, float]:
    """(wrist error with the re-attached calibration, with the pivot fitted in a distorted room, in an ideal room),
    metres, each the mean over the session's samples of the distance from the true wrist."""
    from armnet.body import THESIS_USERS, part_poses
    from armnet.motion import wrist_pivot_motion
    from armnet.poses import Poses
    from armnet.virtual_sensors import Imperfections, distortion_field, sensor_track
    from armnet.wrist_pivot import fit_pivot, offset_from_pivot

    users = sorted(THESIS_USERS)
    motion = wrist_pivot_motion(THESIS_USERS[users[seed % len(users)]], side=side, seed=seed)
    part = f"{side}_hand"
    cap = sensor_track(motion, imperfections=Imperfections(distortion_m=0.0, reattach_offset_m=reattach_m),
                       seed=1000 + seed)
    station = next(k for k, p in cap.calibration.stations.items() if p == part)
    clean = cap.track.stations[station]
    room = distortion_field(np.random.default_rng(2000 + seed), Imperfections())  # the thesis's +-2 cm, smooth
    distorted = Poses(clean.pos + room(clean.pos), clean.rot)

    def err(cal) -> float:  # the wrist each calibration reads from the undistorted samples
        pos = cap.to_world(part_poses({station: clean}, cal)[part]).pos
        return float(np.linalg.norm(pos - cap.motion.wrist[side], axis=1).mean())

    what = f"session {seed} {part}"
    return (err(cap.calibration), err(offset_from_pivot(cap.calibration, part, fit_pivot(distorted, what=what))),
            err(offset_from_pivot(cap.calibration, part, fit_pivot(clean, what=what))))


def main(argv=None) -> int:
    from armnet.wrist_pivot import PivotError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=40)
    ap.add_argument("--reattach-cm", type=float, default=1.5)
    args = ap.parse_args(argv)
    rows, refused = [], 0
    for seed in range(args.sessions):
        for side in ("right", "left"):
            try:
                rows.append(session(seed, side, args.reattach_cm / 100))
            except PivotError as exc:
                refused += 1
                print(f"bench_pivot: {exc}", file=sys.stderr)
    r = 100 * np.array(rows)
    print(f"wrist_offset_err_cm_reattached_median={np.median(r[:, 0]):.2f}")
    print(f"wrist_offset_err_cm_reattached_p95={np.percentile(r[:, 0], 95):.2f}")
    print(f"wrist_pivot_err_cm_median={np.median(r[:, 1]):.2f}")
    print(f"wrist_pivot_err_cm_p95={np.percentile(r[:, 1], 95):.2f}")
    print(f"wrist_pivot_err_cm_ideal_room_median={np.median(r[:, 2]):.2f}")
    print(f"wrist_pivot_refused={refused}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
