"""``armnet predict``: the live pipeline over a BVH file (virtual sensors -> network -> IK), elbows as CSV.

The CSV has the header ``frame,left_x,left_y,left_z,right_x,right_y,right_z`` and one row per kept BVH motion
frame (0-based BVH frame numbers; a rig's skipped frames, e.g. the CMU Daz T-pose and blend frames 0-7, are
absent), elbows in metres in the BVH's own world axes. The command also prints the elbow error against the BVH's
own elbows (mean, median, 95th percentile; the thesis's positional error, 4.1.3).

Exit codes: 0 done; 2 bad input (BVH, rig, model file refused: the message names the file); 3 the model ran but
gave non-finite outputs for some frames (those frames hold the heuristic's elbows; the CSV is written and the count
is printed), so its results are not the model's.
"""

from __future__ import annotations

import argparse
import csv
import sys
import warnings
from pathlib import Path

import numpy as np

from armnet.metrics import elbow_distances, error_summary
from armnet.mocap import load_bvh_body_motion
from armnet.poses import BodyMotion
from armnet.rig_pose import BodySolve
from armnet.rotations import apply
from armnet.spine import frames_from_track, solve_frames
from armnet.virtual_sensors import VirtualCapture, sensor_track

HEADER = ("frame", "left_x", "left_y", "left_z", "right_x", "right_y", "right_z")
SENSOR_PARTS = ("torso", "right_hand", "left_hand")


def load_default_predictor(model: str | None):
    """``armnet.model.load_predictor``: the given model file, or the shipped default (its fallback when none)."""
    from armnet.model import HeuristicPredictor, default_model_path, load_predictor

    if model is None and not default_model_path().exists():
        return HeuristicPredictor()
    return load_predictor(model)


def predict_elbows(motion: BodyMotion, predictor) -> dict[str, np.ndarray]:
    """Predicted elbows (N,3) per side in the motion's world frame, through perfect virtual sensors: the BVH's
    frames (``armnet.spine.frames_from_track``) through the spine's one solve (``armnet.spine.solve_frames``, as
    live and the bake, without a rig)."""
    cap = sensor_track(motion, parts=SENSOR_PARTS)
    predictor.reset()
    body = solve_frames(None, frames_from_track(cap.track), cap.calibration, predictor)
    return elbows_in_world(body, cap)


def elbows_in_world(body: BodySolve, cap: VirtualCapture) -> dict[str, np.ndarray]:
    """A solve's elbows (N,3) per side in the capture's world frame (the BVH's), metres."""
    torso = body.parts["torso"]
    return {side: cap.points_to_world(apply(torso.rot, arm.elbow) + torso.pos) for side, arm in body.arms.items()}


def write_csv(path: str | Path, frames: np.ndarray, elbows: dict[str, np.ndarray]) -> None:
    """Write the elbow CSV (see the module docstring)."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        for i, frame in enumerate(frames):
            w.writerow([int(frame)] + [f"{v:.6f}" for side in ("left", "right") for v in elbows[side][i]])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bvh", required=True, help="BVH file to animate through virtual sensors")
    parser.add_argument("--out", required=True, help="CSV to write: frame,left_x,...,right_z (metres)")
    parser.add_argument("--model", default=None,
                        help="model file (.onnx) or 'heuristic'; default the shipped default model")
    parser.add_argument("--rig", default=None,
                        help="naming convention (daz, mixamo, bandai, ...), rig mapping JSON or a Rig panel "
                             "bone-map preset; default: detected from joint names and structure (units from the "
                             "skeleton)")
    parser.add_argument("--skip-frames", type=int, default=None, help="leading frames to drop (default: rig's)")


def run(args: argparse.Namespace) -> int:
    motion = load_bvh_body_motion(args.bvh, args.rig, args.skip_frames)
    predictor = load_default_predictor(args.model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # reported once below, with the count
        elbows = predict_elbows(motion, predictor)
    if not all(np.isfinite(e).all() for e in elbows.values()):
        raise ValueError(f"{args.bvh}: the pipeline gave non-finite elbows; nothing written")
    write_csv(args.out, motion.meta["frames"], elbows)
    name = getattr(predictor, "name", type(predictor).__name__)
    err = error_summary(np.concatenate([elbow_distances(motion.elbow[s], elbows[s]) for s in ("left", "right")]))
    print(f"{args.bvh}: skeleton {motion.meta['rig']} ({motion.meta['unit_m']:g} m per file unit)")
    print(f"{args.out}: {len(motion)} frames, predictor {name}; elbow error against the BVH's own elbows: "
          f"mean {err['mean_cm']:.2f} cm, median {err['median_cm']:.2f} cm, p95 {err['p95_cm']:.2f} cm")
    bad = int(getattr(predictor, "fallback_frames", 0))
    if bad:
        print(f"armnet predict: error: the model {name} gave non-finite outputs for {bad} arm-frame(s) of "
              f"{2 * len(motion)}; those use the heuristic elbow", file=sys.stderr)
        return 3
    return 0
