"""The calibration rows of docs/training.md: ``python -m training.mount_ablation --mocap DIR --mocap-extra DIR``.

The ablation protocol (:mod:`training.ablation`: one seed, ``epochs``, ``max_frames`` patterns per fold, measured
through the exported file) on the default folds plus the third source (``loso:cmu_asf``), with every take turned
into one recording session (:func:`training.data.session_arms`): sensors re-attached per take as a person
strapping them on again would (:func:`training.data.remount`), the hand sensor's mounting self-calibrated from the
take (:mod:`armnet.mount_calibration`), or only the residual error a known-pose calibration would leave.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from training import ablation

FOLDS = ablation.FOLDS + ("loso:cmu_asf",)
AUG = {"sensors": 1}
AUG_CAL = {"sensors": 1, "calibrate": True}       # the augmented copies self-calibrated too
HAND_ONLY = {"torso_rot_sd_deg": 0.0, "torso_offset_sd_m": 0.0}
OFFSETS_ONLY = {"hand_rot_sd_deg": 0.0, "torso_rot_sd_deg": 0.0}
TURNS_ONLY = {"hand_offset_sd_m": 0.0, "torso_offset_sd_m": 0.0}
PIVOT_OFFSET_SD_M = 0.0033  # per axis: what the wrist pivot leaves of the hand sensor's offset (bench_pivot)
AUG_PIVOT = {"sensors": 1, "hand_offset_sd_m": PIVOT_OFFSET_SD_M}
VARIANTS: dict[str, dict] = {
    "v2 recipe, takes as captured": {"augment": AUG},
    "+ hand mounting self-calibrated per take": {"augment": AUG_CAL, "sessions": {"calibrate": True}},
    "sensors re-attached per take (hand 8 deg / 1.5 cm, torso 5 deg / 2 cm)": {"augment": AUG,
                                                                              "sessions": {"remount": {}}},
    "re-attached + hand self-calibration": {"augment": AUG_CAL, "sessions": {"remount": {}, "calibrate": True}},
    "known-pose calibration (left: hand 3 deg, torso 2 deg, offsets)": {
        "augment": AUG, "sessions": {"remount": {"hand_rot_sd_deg": 3.0, "torso_rot_sd_deg": 2.0}}},
    "hand sensor re-attached only": {"augment": AUG, "sessions": {"remount": HAND_ONLY}},
    "hand re-attached only + hand self-calibration": {"augment": AUG_CAL,
                                                      "sessions": {"remount": HAND_ONLY, "calibrate": True}},
    "sensors re-attached, offsets only (no turns)": {"augment": AUG, "sessions": {"remount": OFFSETS_ONLY}},
    "sensors re-attached, turns only (no offsets)": {"augment": AUG, "sessions": {"remount": TURNS_ONLY}},
    "turns only + hand self-calibration": {"augment": AUG_CAL, "sessions": {"remount": TURNS_ONLY, "calibrate": True}},
    # the hand offset a wrist pivot leaves (armnet.wrist_pivot; benchmarks/bench_pivot.py: 0.55 cm from the wrist,
    # median over emulated sessions, against 2.26 cm re-attached; a 3-D normal of 0.33 cm per axis: 0.53 cm)
    "re-attached + wrist pivot (hand offset left: 0.33 cm per axis)": {
        "augment": AUG, "sessions": {"remount": {"hand_offset_sd_m": PIVOT_OFFSET_SD_M}}},
    # a model trained for pivot-calibrated sessions: its augmented copies' wrist estimates moved as little
    "trained for the pivot (augmented hand offset 0.33 cm), takes as captured": {"augment": AUG_PIVOT},
    "trained for the pivot, re-attached + wrist pivot": {
        "augment": AUG_PIVOT, "sessions": {"remount": {"hand_offset_sd_m": PIVOT_OFFSET_SD_M}}},
    "trained for the pivot, re-attached without it": {"augment": AUG_PIVOT, "sessions": {"remount": {}}},
    "re-attached + hand self-calibration, wrist estimate too": {
        "augment": {"sensors": 1, "calibrate": "wrist"},
        "sessions": {"remount": {}, "calibrate": True, "calibrate_wrist": True}},
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    p.add_argument("--mocap-extra", default=os.environ.get("ARMNET_MOCAP_EXTRA_DIR"))
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--max-frames", type=int, default=20000)
    p.add_argument("--out", default="out/mount_ablation")
    p.add_argument("--variants", nargs="+", metavar="TEXT",
                   help="only the variants whose names contain one of these (default: every variant)")
    args = p.parse_args(argv)
    if not args.mocap:
        p.error("--mocap (or ARMNET_MOCAP_DIR) is needed")
    chosen = {k: v for k, v in VARIANTS.items() if not args.variants or any(t in k for t in args.variants)}
    if not chosen:
        p.error(f"no variant matches {args.variants}")
    ablation.run([args.mocap, args.mocap_extra], Path(args.out), variants=chosen, fold_names=FOLDS,
                 epochs=args.epochs, max_frames=args.max_frames)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
