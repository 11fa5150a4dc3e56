"""Personalisation on a performer the shipped model never saw: fine-tune on 0.5, 1, 2 and 5 minutes of that
performer's takes, measure on the same performer's other clips.

Data: the first Bandai performer group the generic model (``--generic``, default the shipped one) was not trained on
(its metadata's ``training.performers``; when the shipped model saw every performer, the generic model is its
recipe retrained without the first Bandai LOPO group, at ``bench_accuracy``'s fold size, about a minute) of the mocap
folder (``ARMNET_MOCAP_DIR`` or ``--mocap``). Its clips 1-6 of every content and style become takes through
``armnet convert-bvh``'s own function (virtual sensors with FASTRAK imperfections, torso, head, both hands, both
upper arms); the budgets take whole takes in a seeded order, the last one cut to the budget. Clips 7-8 are the
test: every frame through the live path of ``armnet predict`` (virtual sensors -> network -> IK) against the BVH's
own elbows, for the generic (shipped) and each personalised model on the same frames.

Prints ``generic_elbow_cm_<b>``, ``personalised_elbow_cm_<b>``, ``personalise_seconds_<b>`` (the whole
personalisation: reading the takes, fine-tuning, export, the forgetting guard) and
``forgetting_guard_increase_cm_<b>`` (elbow error change on the shipped model's own validation data).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BUDGETS_MIN = (0.5, 1, 2, 5)
TEST_TAKES = (7, 8)


def budget_name(b: float) -> str:
    return f"{b:g}".replace(".", "p") + "min"


def test_error_cm(predictor, motions) -> float:
    from armnet.commands.predict import predict_elbows
    from armnet.metrics import elbow_distances

    d = []
    for m in motions:
        el = predict_elbows(m, predictor)
        d += [elbow_distances(m.elbow[s], el[s]) for s in ("left", "right")]
    return float(np.concatenate(d).mean() * 100)


def cut_take(src: Path, dst: Path, seconds: float) -> None:
    """A copy of the take ``src`` with only its first ``seconds`` of records."""
    from armnet.takes import TakeWriter, open_take

    take = open_take(src)
    rows = take.rows[take.rows["arrival_s"] - take.rows["arrival_s"][0] <= seconds]
    with TakeWriter(dst, labels=take.labels, stations=take.stations, units=take.units,
                    output_list={s: take.output_list(s) for s in take.stations}, source="bench cut",
                    calibration=take.calibration()) as w:
        w.append([r for r in take.to_records()[:len(rows)]])


def _calibrated(take):
    from armnet.body import calibrate_upper_arm_offsets

    cal = take.calibration()
    return calibrate_upper_arm_offsets(take.sensor_track(sorted(cal.stations)).stations, cal)


def _fold_model(mocap: str, work: Path) -> tuple[str, Path]:
    """The shipped model's recipe trained without the first Bandai LOPO group (whole performers; the fold
    ``bench_accuracy`` measures, at its size): (that group's performer, the model file)."""
    from training import crossval, default_model

    arms = crossval.load_arms([mocap, os.environ.get("ARMNET_MOCAP_EXTRA_DIR")], log=sys.stderr)
    fold = next(f for f in crossval.folds(arms, ("lopo",)) if f.held_out[0].startswith("bandai"))
    train, _ = fold.split(arms)
    train = crossval.cap_frames(train, default_model.FOLD_MAX_FRAMES, np.random.default_rng(0))
    path = work / f"lopo_{fold.name}.onnx"
    default_model.recipe_predictor(max_epochs=default_model.FOLD_EPOCHS)(train, path)
    print(f"generic_model=recipe without {','.join(fold.held_out)} (LOPO fold, benchmark size)")
    return fold.held_out[0], path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    ap.add_argument("--generic", help="the model to personalise (default: the shipped one); it must not have seen "
                                      "the Bandai performer measured on")
    ap.add_argument("--budgets", type=float, nargs="*", default=list(BUDGETS_MIN))
    ap.add_argument("--imperfect", action="store_true", help="takes with FASTRAK imperfections (default: perfect)")
    ap.add_argument("--calibrate-upper-arm", action="store_true",
                    help="measure the upper-arm offsets from each take (armnet.body.calibrate_upper_arm_offsets)")
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--anchor", type=float, default=None)
    ap.add_argument("--epochs", type=int, default=None)
    args = ap.parse_args()
    if not args.mocap:
        print("bench_personalise: skipped (set ARMNET_MOCAP_DIR)", file=sys.stderr)
        return
    from armnet import model as armodel
    from armnet.commands.convert_bvh import convert
    from armnet.mocap import load_bvh_body_motion, mocap_files
    from armnet.takes import open_take
    from training.personalise import PersonaliseConfig, personalise
    from training.takes_data import load_take_data

    generic_path = Path(args.generic) if args.generic else armodel.default_model_path()
    seen = set(armodel.read_metadata(generic_path).get("training", {}).get("performers", []))
    every = mocap_files(args.mocap)
    group = next((g for g in sorted({f.labels.performer for f in every}) if g.startswith("bandai") and g not in seen),
                 None)
    work = tempfile.TemporaryDirectory(prefix="armnet-personalise-")
    if group is None:   # the shipped model saw everyone: its recipe's LOPO fold model for the first Bandai group
        group, generic_path = _fold_model(args.mocap, Path(work.name))
    files = [f for f in every if f.labels.performer == group]
    pool = [f for f in files if f.labels.take not in TEST_TAKES]
    test = [f for f in files if f.labels.take in TEST_TAKES]
    motions = [load_bvh_body_motion(f.path) for f in test]
    generic = test_error_cm(armodel.OnnxPredictor(generic_path), motions)
    print(f"personalise_group={group}")
    print(f"test_clips={len(test)}")
    print(f"test_frames={sum(len(m.t) for m in motions)}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        takes = [convert(f.path, tmp / "pool", seed=i, imperfect=args.imperfect) for i, f in enumerate(pool)]
        order = np.random.default_rng(0).permutation(len(takes))
        durations = {}
        for p in takes:
            a = open_take(p).rows["arrival_s"]
            durations[p] = float(a[-1] - a[0])
        print(f"pool_minutes={sum(durations.values()) / 60:.2f}")
        for b in args.budgets:
            folder = tmp / f"b{b:g}"
            left = b * 60.0
            for k in order:
                if left <= 0:
                    break
                p = takes[k]
                if durations[p] <= left:
                    shutil.copytree(p, folder / p.name)
                else:
                    cut_take(p, folder / p.name, left)
                left -= durations[p]
            out = tmp / f"personal_{b:g}.onnx"
            t0 = time.perf_counter()
            td = load_take_data(folder, progress=False, calibration_for=_calibrated if args.calibrate_upper_arm else None)
            cfg = PersonaliseConfig(**{k: v for k, v in (("lr", args.lr), ("anchor", args.anchor),
                                                          ("max_epochs", args.epochs)) if v is not None})
            report = personalise(generic_path, td.arms, out, cfg=cfg, data_summary=td.summary(), mocap=args.mocap,
                                 progress=False)
            seconds = time.perf_counter() - t0
            name = budget_name(b)
            print(f"takes_seconds_{name}={td.summary()['seconds']:.1f}")
            print(f"generic_elbow_cm_{name}={generic:.3f}")
            print(f"personalised_elbow_cm_{name}={test_error_cm(armodel.OnnxPredictor(out), motions):.3f}")
            print(f"personalise_seconds_{name}={seconds:.1f}")
            print(f"personalise_epochs_{name}={report['training']['fine_tune']['epochs']}")
            print(f"personalise_guard_seconds_{name}={report['seconds_guard']:.1f}")
            print(f"forgetting_guard_increase_cm_{name}={report['errors']['forgetting_guard']['increase_cm']:.3f}",
                  flush=True)
    work.cleanup()


if __name__ == "__main__":
    main()
