"""Elbow error with IK on people and capture sources a model never saw: LOPO and LOSO folds, per source, both arms.

What it does (bounded: about 5 minutes on two idle cores, 15-30 when they are shared):

1. Loads every BVH under ARMNET_MOCAP_DIR and ARMNET_MOCAP_EXTRA_DIR (files that do not load are skipped with the
   reason printed). A source is the first folder (bandai, cmu_daz, cmu_asf).
2. The shipped model on the performers it was not trained on (its metadata lists its training performers):
   ``elbow_err_cm_shipped_unseen[_<source>]``, and the same motion on the thesis users' body proportions
   (``..._unseen_thesis_proportions``), beside the heuristic fallback and the best fixed elbow direction on the
   same frames. The shipped model trains on every performer, so it has none: then the LOPO/LOSO figures its
   metadata recorded when it was trained (``elbow_err_cm_shipped_recorded_<lopo|loso>``) are printed instead,
   and step 3 measures the recipe again.
3. Leave-one-performer-out (``training.crossval.LOPO_FOLDS``: 5 folds of whole performer groups) and
   leave-one-source-out (one fold per source): the shipped model's recipe (``training.default_model``) retrained
   per fold at benchmark size (one seed, at most ``--epochs`` epochs, at most ``--max-frames`` real training
   frames plus the recipe's augmented copies), measured on the held-out arms through the exported ONNX file. Prints
   ``elbow_err_cm_lopo``, ``elbow_err_p95_cm_lopo``, ``elbow_err_cm_loso`` (+ p95), per source and per fold, and
   the heuristic's figures on the same frames (``..._heuristic``). Each held-out frame counts once.

Also: ``elbow_err_cm_builtin_<shipped|heuristic>_<side>``, the built-in procedural subject (armnet.motion, rand
task, every thesis user, exact joints). ``--quick`` stops after step 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

from training.default_model import FOLD_EPOCHS, FOLD_MAX_FRAMES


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


def _print_summary(prefix: str, results) -> None:
    from training import evaluate

    s = evaluate.summary(results)["with_ik"]
    print(f"elbow_err_cm_{prefix}={s['mean_cm']:.2f}")
    print(f"elbow_err_p95_cm_{prefix}={s['p95_cm']:.2f}")


def shipped_unseen(arms, model=None) -> None:
    """Step 2: the shipped model (and baselines) on every performer it was not trained on, per source. A model
    trained on every performer has none: then its recorded recipe figures (its metadata's LOPO/LOSO folds) are
    printed instead, and the fold step below re-measures them."""
    from armnet.model import FixedDirectionPredictor, HeuristicPredictor, load_predictor
    from training import evaluate

    shipped = load_predictor(model)
    seen = set(shipped.meta.get("training", {}).get("performers", []))
    unseen = [a for a in arms if a.labels["performer"] not in seen]
    print(f"shipped_unseen_performers={','.join(sorted({a.labels['performer'] for a in unseen})) or 'none'}")
    print(f"shipped_unseen_frames_both_arms={sum(len(a) for a in unseen)}")
    if not unseen:
        errors = shipped.meta.get("errors", {})
        for protocol in ("lopo", "loso"):
            if f"{protocol}_mean_cm" in errors:
                print(f"elbow_err_cm_shipped_recorded_{protocol}={errors[f'{protocol}_mean_cm']:.2f}")
                print(f"elbow_err_p95_cm_shipped_recorded_{protocol}={errors[f'{protocol}_p95_cm']:.2f}")
        return
    trained_on = [a for a in arms if a.labels["performer"] in seen] or arms
    predictors = {"shipped": shipped, "heuristic": HeuristicPredictor(),
                  "fixed_dir": FixedDirectionPredictor(best_fixed_direction(trained_on), "best-fixed-direction")}
    rescaled = thesis_proportions(unseen)
    for name, pred in predictors.items():
        res = evaluate.run(pred, unseen)
        _print_summary(f"{name}_unseen", res)
        for src in sorted({a.labels["source"] for a in unseen}):
            _print_summary(f"{name}_unseen_{src}", [r for r in res if r.arm.labels["source"] == src])
        _print_summary(f"{name}_unseen_thesis_proportions", evaluate.run(pred, rescaled))


def thesis_proportions(arms, seed: int = 0):
    """Every other arm with the joint angles kept and the segment lengths and shoulder width of a random thesis
    user (table A.1): the same unseen motion on the body proportions FASTRAK users have (the mocap has two)."""
    from armnet.body import THESIS_USERS
    from training import data

    rng = np.random.default_rng(seed)
    users = list(THESIS_USERS.values())
    out = []
    for a in arms[::2]:
        u = users[rng.integers(len(users))]
        out.append(data.rescale_arm(a, u.upper_arm_m, u.forearm_m,
                                    u.shoulder_half_width_m / a.measurements.shoulder_half_width_m))
    return out


def builtin_subject(model=None, seconds: float = 20.0) -> None:
    """The built-in procedural subject (armnet.motion, its swivel and hand roll from people's table), rand task
    for each thesis user, exact joints (no sensor error): the shipped model against the heuristic, per arm."""
    from armnet.body import THESIS_USERS
    from armnet.model import HeuristicPredictor, load_predictor
    from armnet.motion import task_motion
    from training import data, evaluate

    preds = {"shipped": load_predictor(model), "heuristic": HeuristicPredictor()}
    res = {(n, s): [] for n in preds for s in ("right", "left")}
    for user in THESIS_USERS.values():
        motion = task_motion("rand", user, seed=1, duration_s=seconds, rate_hz=60.0)
        for arm in data.arms_from_motion(motion):
            for name, pred in preds.items():
                res[name, arm.labels["side"]].append(evaluate.run_arm(pred, arm))
    for (name, side), r in res.items():
        print(f"elbow_err_cm_builtin_{name}_{side}={evaluate.summary(r)['with_ik']['mean_cm']:.2f}")


def reusing(train_fn):
    """``train_fn`` that loads the fold's model file when it already exists (same folds, same recipe: the caller's
    responsibility) and trains it otherwise."""
    from pathlib import Path

    from armnet.model import OnnxPredictor

    def fn(train_arms, path):
        return OnnxPredictor(path) if Path(path).exists() else train_fn(train_arms, path)

    return fn


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    ap.add_argument("--mocap-extra", default=os.environ.get("ARMNET_MOCAP_EXTRA_DIR"))
    ap.add_argument("--model", default=None, help="model file to measure as 'shipped' (default: the shipped one)")
    ap.add_argument("--quick", action="store_true", help="only the shipped model on unseen performers (no training)")
    ap.add_argument("--epochs", type=int, default=FOLD_EPOCHS, help="most epochs per fold network")
    ap.add_argument("--max-frames", type=int, default=FOLD_MAX_FRAMES,
                    help="most real training frames (both arms) per fold")
    ap.add_argument("--protocols", nargs="*", default=["lopo", "loso"])
    ap.add_argument("--out", default="out/bench_accuracy")
    ap.add_argument("--reuse-folds", action="store_true",
                    help="measure a fold's model already in --out (<protocol>_<fold>.onnx, e.g. from runs of "
                         "--protocols split over processes) instead of retraining it")
    args = ap.parse_args(argv)
    if not args.mocap:
        builtin_subject(args.model)
        print("bench_accuracy: mocap figures skipped (set ARMNET_MOCAP_DIR)", file=sys.stderr)
        return 0
    if not args.mocap_extra:
        print("bench_accuracy: ARMNET_MOCAP_EXTRA_DIR not set; measuring on ARMNET_MOCAP_DIR only", file=sys.stderr)
    torch.set_num_threads(1)
    from armnet.model import HeuristicPredictor
    from training import crossval
    from training.default_model import recipe_predictor

    t0 = time.time()
    builtin_subject(args.model)
    arms = crossval.load_arms([args.mocap, args.mocap_extra])
    print(f"sources={','.join(sorted({a.labels['source'] for a in arms}))}")
    print(f"frames_both_arms={sum(len(a) for a in arms)}")
    shipped_unseen(arms, args.model)
    if not args.quick:
        fold_list = crossval.folds(arms, tuple(args.protocols))
        print(f"folds={','.join(f'{f.protocol}:{f.name}' for f in fold_list)}")
        print(f"fold_recipe=default recipe, 1 seed, <= {args.epochs} epochs, <= {args.max_frames} real training frames + augmented copies")
        train_fn = recipe_predictor(seeds=(0,), max_epochs=args.epochs)
        if args.reuse_folds:
            train_fn = reusing(train_fn)
        results = crossval.run_folds(arms, fold_list, train_fn,
                                     {"heuristic": HeuristicPredictor()}, max_train_frames=args.max_frames,
                                     out_dir=args.out)
        crossval.print_figures(crossval.summarise(results, "model"))
        crossval.print_figures(crossval.summarise(results, "heuristic"), suffix="_heuristic")
    print(f"bench_seconds={time.time() - t0:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
