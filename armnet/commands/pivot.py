"""``armnet pivot``: the hand sensor's offset to the wrist from a wrist-pivot take (:mod:`armnet.wrist_pivot`).

Record a few seconds with the forearm resting still and the hand waving about the wrist (up and down, side to
side): ``armnet record --seconds 8 ...``, or the add-on's Record with *Stop after*. Then::

    armnet pivot PIVOT.take --part right_hand [--calibration USER.json] [--out USER.json]

prints the fitted wrist point, the new offset O beside the calibration's and the fit's quality, and with ``--out``
writes the calibration with the new offset (the add-on's saved-user format, which ``armnet record --calibration``
and the add-on's Load User read).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("take", help="the pivot take (a .take directory)")
    from armnet.wrist_pivot import HAND_PARTS

    parser.add_argument("--part", choices=HAND_PARTS, default="right_hand", help="the hand that waved")
    parser.add_argument("--calibration", help="calibration JSON to start from (default: the take's own)")
    parser.add_argument("--out", help="write the calibration with the new offset here (saved-user JSON)")


def run(args) -> int:
    from armnet.take_calibration import load_user_file
    from armnet.takes import TakeError, open_take
    from armnet.wrist_pivot import fit_pivot, offset_from_pivot

    try:
        take = open_take(args.take)
        user, cal = load_user_file(args.calibration) if args.calibration else (None, take.calibration())
    except TakeError as exc:
        raise ValueError(str(exc)) from None
    # the station the take recorded the hand on (its own map), whatever the calibration file maps
    station = next((k for k, p in take.stations.items() if p == args.part), None)
    if station is None:
        raise ValueError(f"{args.take}: the take has no station for {args.part}")
    if args.part not in cal.stations.values():
        raise ValueError(f"{args.calibration or args.take}: the calibration maps no station to {args.part}")
    try:
        _, poses = take.station_poses(station)
    except TakeError as exc:
        raise ValueError(str(exc)) from None
    fit = fit_pivot(poses, what=f"{Path(args.take).name} station {station} ({args.part})")
    new = offset_from_pivot(cal, args.part, fit)
    old_o, new_o = cal.offset(args.part).offset_m, new.offset(args.part).offset_m
    cm = lambda v: ", ".join(f"{x * 100:.2f}" for x in v)  # noqa: E731
    print(f"{args.part} (station {station}): {fit.frames} of {fit.frames_given} samples, wrist fixed to "
          f"{fit.rms_m * 100:.2f} cm RMS, turns {fit.spread_deg[0]:.0f}/{fit.spread_deg[1]:.0f}/"
          f"{fit.spread_deg[2]:.0f} deg")
    moved_cm = float(((new_o - old_o) ** 2).sum() ** 0.5 * 100)
    print(f"offset O (part axes, cm): {cm(new_o)}  (was {cm(old_o)}; moved {moved_cm:.2f} cm)")
    if args.out:
        Path(args.out).write_text(json.dumps({"user": user or take.labels.user, "calibration": new.to_dict(),
                                              "wrist_pivot": {args.part: dict(fit.to_dict(), take=take.name)}},
                                             indent=1), encoding="utf-8")
        print(f"wrote {args.out}")
    return 0
