"""``python -m training <command>``: train, train-default, evaluate, experiments."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def _mocap(args) -> str:
    d = args.mocap or os.environ.get("ARMNET_MOCAP_DIR")
    if not d:
        raise SystemExit("training: give --mocap DIR (or set ARMNET_MOCAP_DIR)")
    return d


def cmd_train(args) -> int:
    if args.takes:
        from training.train_takes import run_train_takes

        return run_train_takes(args)
    if args.from_model is not None:
        raise SystemExit("training: --from-model personalises on takes: give --takes DIR")
    from training import evaluate, pipeline
    from training.train import plot_curves
    from armnet.model import OnnxPredictor

    kind = pipeline.get_kind(args.kind, tuple(args.hidden) if args.hidden else None,
                             **({"max_epochs": args.epochs} if args.epochs else {}))
    arms = pipeline.load_mocap_arms(_mocap(args), exclude=tuple(args.exclude))
    net, hist, summary = pipeline.train_kind(kind, arms, seed=args.seed,
                                             augment={"proportions": args.aug_proportions, "noise": args.aug_noise})
    out = Path(args.out)
    pipeline.export_kind(net, kind, out, out.stem, arms, summary)
    plot_curves(hist, out.with_suffix(".curves.png"), f"{args.kind} {summary['shape']}")
    result = dict(summary)
    if args.exclude:
        test = pipeline.load_mocap_arms(_mocap(args), performers=tuple(args.exclude))
        result["errors_held_out"] = evaluate.summary(evaluate.run(OnnxPredictor(out), test))
    print(json.dumps(result, indent=1))
    return 0


def cmd_train_default(args) -> int:
    from training.default_model import train_default

    extra = args.mocap_extra or os.environ.get("ARMNET_MOCAP_EXTRA_DIR")
    report = train_default([_mocap(args), extra], Path(args.out) if args.out else None, Path(args.report_dir),
                           folds=not args.no_folds)
    errors = {k: v for k, v in report["errors"].items() if k != "summary"}
    print(json.dumps({"errors": errors, "training": report["training"]}, indent=1))
    return 0


def cmd_evaluate(args) -> int:
    from armnet.model import load_predictor
    from training import evaluate, pipeline

    predictor = load_predictor(args.model)
    arms = pipeline.load_mocap_arms(_mocap(args), performers=tuple(args.performers) if args.performers else None)
    print(json.dumps(evaluate.summary(evaluate.run(predictor, arms)), indent=1))
    return 0


def cmd_swivel_table(args) -> int:
    from training import swivel_fit

    print(swivel_fit.main(_mocap(args), args.out, args.mocap_extra))
    return 0


def cmd_ablation(args) -> int:
    from training import ablation

    ablation.run([_mocap(args), args.mocap_extra or os.environ.get("ARMNET_MOCAP_EXTRA_DIR")], Path(args.out),
                 ablation.select(args.variants), None if args.folds == ["all"] else (args.folds or ablation.FOLDS),
                 epochs=args.epochs, max_frames=args.max_frames, seeds=tuple(args.seeds))
    return 0


def cmd_ablation_seeds(args) -> int:
    from training import ablation

    print(ablation.over_seeds([json.loads((Path(d) / "ablation.json").read_text()) for d in args.runs]))
    return 0


def cmd_error_analysis(args) -> int:
    from training import error_analysis

    print(error_analysis.run([_mocap(args), args.mocap_extra or os.environ.get("ARMNET_MOCAP_EXTRA_DIR")],
                             Path(args.out), args.model))
    return 0


def cmd_experiments(args) -> int:
    from training import experiments

    experiments.main(args)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m training", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train one model kind on takes or a mocap folder and export it; "
                       "--from-model personalises an existing model on takes")
    t.add_argument("--kind", default="window", choices=["thesis", "frame", "window"])
    t.add_argument("--mocap")
    t.add_argument("--takes", help="a folder of takes with upper-arm sensors (armnet record, the add-on, "
                   "armnet convert-bvh); trains on them instead of --mocap")
    t.add_argument("--select", action="append", default=[],
                   help="thesis set name(s) of the takes, e.g. B-rot-1,2 or all-both-1,2 (repeatable; default: all)")
    t.add_argument("--session", type=int, help="only takes of this session")
    t.add_argument("--from-model", nargs="?", const="default", default=None,
                   help="fine-tune this model file on the takes (personalise; no value: the shipped model)")
    t.add_argument("--val-share", type=float, default=None,
                   help="share of one-second blocks held out for early stopping (0.1 training, 0.2 personalising)")
    t.add_argument("--lr", type=float, help="learning rate (default: the kind's; 1e-3 when personalising)")
    t.add_argument("--anchor", type=float, default=0.0,
                   help="personalising: L2-SP weight pulling the weights back to the original ones (0: off)")
    t.add_argument("--adapt", default="all", choices=["all", "bias", "last"],
                   help="personalising: which parameters move (training.personalise.ADAPT; default all)")
    t.add_argument("--calibrate-upper-arm", action="store_true",
                   help="measure each take's upper-arm sensor offset from its motion (armnet.body."
                        "calibrate_upper_arm_offsets) instead of the recorded one; the takes stay raw")
    t.add_argument("--progress-json", action="store_true",
                   help="print one JSON line per epoch on stdout (for the Blender add-on's Train step)")
    t.add_argument("--exclude", nargs="*", default=[], help="performer groups held out (and measured on)")
    t.add_argument("--hidden", nargs="*", type=int)
    t.add_argument("--epochs", type=int)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--aug-proportions", type=int, default=0)
    t.add_argument("--aug-noise", type=int, default=0)
    t.add_argument("--out", default="out/training/model.onnx")
    t.set_defaults(run=cmd_train)

    d = sub.add_parser("train-default", help="reproduce the shipped default model (armnet/data/default_model.onnx)")
    d.add_argument("--mocap")
    d.add_argument("--mocap-extra", help="a second mocap folder (default: ARMNET_MOCAP_EXTRA_DIR)")
    d.add_argument("--out", help="default: the package's armnet/data/default_model.onnx")
    d.add_argument("--report-dir", default="out/training/default")
    d.add_argument("--no-folds", action="store_true",
                   help="skip the recipe's LOPO/LOSO folds (the file then carries no error figures)")
    d.set_defaults(run=cmd_train_default)

    e = sub.add_parser("evaluate", help="elbow error of a model file (or 'heuristic') on mocap performers")
    e.add_argument("--model")
    e.add_argument("--mocap")
    e.add_argument("--performers", nargs="*")
    e.set_defaults(run=cmd_evaluate)

    w = sub.add_parser("swivel-table", help="fit the built-in subject's elbow swivel table from mocap "
                                            "(armnet/data/swivel_table.json)")
    w.add_argument("--mocap")
    w.add_argument("--mocap-extra", help="a second mocap folder (optional)")
    w.add_argument("--out", help="default: the package's armnet/data/swivel_table.json")
    w.set_defaults(run=cmd_swivel_table)

    a = sub.add_parser("ablation", help="the ablation table of docs/training.md (LOPO/LOSO folds per variant)")
    a.add_argument("--mocap")
    a.add_argument("--mocap-extra", help="default: ARMNET_MOCAP_EXTRA_DIR")
    a.add_argument("--epochs", type=int, default=6)
    a.add_argument("--max-frames", type=int, default=20000)
    a.add_argument("--out", default="out/ablation")
    a.add_argument("--variants", nargs="*", default=[], metavar="TEXT",
                   help="only the variants whose name contains one of these (default: all)")
    a.add_argument("--folds", nargs="*", metavar="PROTOCOL:NAME",
                   help="the folds (default: training.ablation.FOLDS); 'all': every LOPO and LOSO fold")
    a.add_argument("--seeds", nargs="+", type=int, default=[0], help="the members' seeds (default: 0)")
    a.set_defaults(run=cmd_ablation)

    s = sub.add_parser("ablation-seeds", help="one table of ablation runs that differ only in their seeds")
    s.add_argument("runs", nargs="+", metavar="OUT", help="the runs' --out folders (each with ablation.json)")
    s.set_defaults(run=cmd_ablation_seeds)

    r = sub.add_parser("error-analysis", help="plots of elbow error by flexion, hand height, bend, speed, source "
                                              "(docs/error_analysis)")
    r.add_argument("--mocap")
    r.add_argument("--mocap-extra", help="default: ARMNET_MOCAP_EXTRA_DIR")
    r.add_argument("--model", help="default: the shipped model")
    r.add_argument("--out", default="docs/error_analysis")
    r.set_defaults(run=cmd_error_analysis)

    x = sub.add_parser("experiments", help="the thesis's experiments 1-3 on a take collection")
    x.add_argument("--source", default="procedural", choices=["procedural", "mocap"])
    x.add_argument("--mocap")
    x.add_argument("--out", default="out/training/experiments")
    x.add_argument("--quick", action="store_true", help="fewer epochs and structures (smoke run)")
    x.set_defaults(run=cmd_experiments)

    args = p.parse_args(argv)
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
