"""Elbow error with IK on performers held out from training (whole performer groups, never frames), both arms.

Prints ``name=value`` lines: the shipped default model next to the thesis-network replica, a quick per-frame MLP,
the heuristic fallback and IK with the best fixed elbow direction, all on the same frames. The held-out groups are
those the shipped model was trained without (``training.default_model.HELD_OUT``); the replica and the per-frame
MLP are trained here on the same training performers (seeded). Needs ARMNET_MOCAP_DIR (or --mocap).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch


def best_fixed_direction(arms, n_dirs: int = 400, max_frames: int = 6000, seed: int = 0) -> np.ndarray:
    """The fixed upper-arm direction (torso frame, right arm) with the lowest mean IK elbow error on ``arms``."""
    from armnet.ik import ik_correct

    rng = np.random.default_rng(seed)
    pick = [(a, rng.choice(len(a), min(len(a), max_frames // max(len(arms), 1) + 1), replace=False)) for a in arms]
    g = np.arange(n_dirs) + 0.5                       # Fibonacci sphere of candidate directions
    phi, z = np.pi * (1 + 5**0.5) * g, 1 - 2 * g / n_dirs
    dirs = np.stack([np.cos(phi) * np.sqrt(1 - z * z), np.sin(phi) * np.sqrt(1 - z * z), z], 1)
    errs = np.zeros(n_dirs)
    for a, idx in pick:
        m, hand, elbow = a.measurements, a.hand_pos[idx], a.elbow[idx]
        for k, d in enumerate(dirs):
            e = ik_correct(m.shoulder, np.broadcast_to(m.shoulder + m.upper_arm_m * d, hand.shape), hand,
                           m.upper_arm_m, m.forearm_m)
            errs[k] += np.linalg.norm(e - elbow, axis=1).sum()
    return dirs[int(np.argmin(errs))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    ap.add_argument("--model", default=None, help="model file to measure as 'shipped' (default: the shipped one)")
    ap.add_argument("--quick", action="store_true", help="skip training the comparison networks")
    args = ap.parse_args(argv)
    if not args.mocap:
        print("bench_accuracy: skipped (set ARMNET_MOCAP_DIR)", file=sys.stderr)
        return 0
    torch.set_num_threads(2)
    from armnet.model import FixedDirectionPredictor, HeuristicPredictor, OnnxPredictor, load_predictor
    from training import evaluate, pipeline
    from training.default_model import HELD_OUT

    t0 = time.time()
    train_arms = pipeline.load_mocap_arms(args.mocap, exclude=HELD_OUT)
    groups = {g: pipeline.load_mocap_arms(args.mocap, performers=(g,)) for g in HELD_OUT}
    predictors = {"shipped": load_predictor(args.model)}
    predictors["heuristic"] = HeuristicPredictor()
    predictors["fixed_dir"] = FixedDirectionPredictor(best_fixed_direction(train_arms), "best-fixed-direction")
    if not args.quick:
        tmp = "out/bench"
        for name, kind_name in (("thesis_replica", "thesis"), ("frame_mlp", "frame")):
            kind = pipeline.get_kind(kind_name)
            net, _, _ = pipeline.train_kind(kind, train_arms, seed=0, progress=False)
            predictors[name] = OnnxPredictor(pipeline.export_kind(net, kind, f"{tmp}/{name}.onnx", name, train_arms))
    print(f"held_out_groups={','.join(HELD_OUT)}")
    print(f"held_out_frames_both_arms={sum(len(a) for g in groups.values() for a in g)}")
    for name, pred in predictors.items():
        every = []
        for g, arms in groups.items():
            res = evaluate.run(pred, arms)
            every += res
            s = evaluate.summary(res)
            print(f"elbow_err_cm_{name}_{g}={s['with_ik']['mean_cm']:.2f}")
            print(f"elbow_err_p95_cm_{name}_{g}={s['with_ik']['p95_cm']:.2f}")
        s = evaluate.summary(every)
        print(f"elbow_err_cm_{name}={s['with_ik']['mean_cm']:.2f}")
        print(f"elbow_err_median_cm_{name}={s['with_ik']['median_cm']:.2f}")
        print(f"elbow_err_p95_cm_{name}={s['with_ik']['p95_cm']:.2f}")
        print(f"elbow_err_no_ik_cm_{name}={s['without_ik']['mean_cm']:.2f}")
    print(f"bench_seconds={time.time() - t0:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
