"""A short supervised calibration: how many seconds of a new person / source with the upper-arm sensor reach the goals?

``python -m training.calibration_study --mocap DIR --mocap-extra DIR --out out/calib [--seconds 2 10 30 60]
[--folds PROTOCOL:NAME ...] [--epochs 6] [--max-frames 20000] [--personalise-seed 0]
[--split take|content]``

For every fold of :func:`training.crossval.folds` (the benchmark's five LOPO and three LOSO folds; ``--folds``
picks some, in the order given):

1. the fold's unseen model is trained as the benchmark trains it (:mod:`training.ceiling_study`'s ``unseen``
   condition: :func:`training.ceiling_study.training_set`, :func:`training.default_model.recipe_predictor`, members'
   seed 0, ``FOLD_EPOCHS`` / ``FOLD_MAX_FRAMES``);
2. the held-out group is split into halves A and B by take (:func:`training.ceiling_study.take_halves`;
   ``--split content``: by whole (performer, content) units, so B's motions are never in the calibration);
3. for each S of ``--seconds``, the calibration set (:func:`calibration_arms`) is the first S seconds of half A per
   performer of the group, both arms, and the unseen model is personalised on it
   (:func:`training.personalise.personalise`, the default :class:`~training.personalise.PersonaliseConfig`); the
   personalised model is measured on half B (IK elbow error, every B frame once, through the exported file), beside
   the unseen model on the same B frames.

The forgetting guard of ``personalise`` is given a fixed reference (``reference=``) instead of rebuilding the model's
validation blocks from a mocap folder: :data:`GUARD_FRAMES` frames of the fold's training arms
(:func:`training.crossval.cap_frames`, rng 1), so the guard reads "change on the people the fold model trained on"
and costs no BVH loading inside the timed call.

Progress goes to stderr; ``name=value`` lines (``calib_elbow_err_cm_<protocol>_s<S>``, ``..._p95_...``, per source
and ``..._fold_<fold>``; ``..._unseen`` for the unseen model on the same B frames; ``calib_personalise_seconds_...``)
and the markdown table to stdout and ``<out>/calibration.md``; ``<out>/calibration.json`` (resumable: folds and S
already measured with the same settings are kept, the unseen model files in ``<out>/models`` are reused) and the
per-frame errors ``<out>/errors/<protocol>_<fold>_<condition>.npz``.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from training import ceiling_study, crossval, data, evaluate
from training.ceiling_study import GOALS_CM, _natural, take_halves
from training.data import Arm

SECONDS = (2.0, 10.0, 30.0, 60.0)  # default calibration lengths per performer
GUARD_FRAMES = 3000  # frames of the fold's training arms the forgetting guard measures


def frame_rate(arm: Arm) -> float:
    """The arm's frame rate (Hz): one over its median frame interval (cleaning leaves gaps; the median ignores them)."""
    dt = np.diff(arm.t)
    dt = dt[dt > 0]
    if not dt.size:
        raise ValueError("frame_rate: an arm needs two frames at different times")
    return float(1.0 / np.median(dt))


def _take_key(a: Arm) -> tuple:
    lab = a.labels
    return (_natural(str(lab.get("performer", ""))), _natural(str(lab.get("content", ""))), _natural(lab["take"]))


def calibration_arms(half_a: list[Arm], seconds: float) -> list[Arm]:
    """The calibration set of ``seconds`` per performer: for each performer of ``half_a``, its takes in A's order
    (performer, content, take name; numbers by value, as :func:`training.ceiling_study.take_halves` orders them),
    each take's arms (right and mirrored left, both recorded in the same session time) from their first frame, until
    ``seconds`` of recording are gathered. A take contributes ``min(its length, what is still missing)`` seconds;
    each arm keeps its first ``round(those seconds * its frame rate)`` frames (at most all of them), so both arms of
    a take cover the same time. Arms left with fewer than two frames are dropped. Only ``half_a``'s arms are read."""
    if seconds <= 0:
        raise ValueError("calibration_arms: seconds must be positive")
    takes: dict[str, list[Arm]] = {}
    for a in sorted(half_a, key=lambda a: (_take_key(a), str(a.labels.get("side", "")))):
        takes.setdefault(a.labels["take"], []).append(a)
    used: dict[str, float] = {}
    out = []
    for arms in takes.values():
        performer = str(arms[0].labels.get("performer", ""))
        missing = seconds - used.get(performer, 0.0)
        if missing <= 1e-9:
            continue
        rates = [frame_rate(a) for a in arms]
        length = max(len(a) / r for a, r in zip(arms, rates, strict=True))
        take_s = min(length, missing)
        for a, r in zip(arms, rates, strict=True):
            n = min(len(a), int(round(take_s * r)))
            if n >= 2:
                out.append(a.subset(np.arange(n)))
        used[performer] = used.get(performer, 0.0) + take_s
    return out


def seconds_per_performer(arms: list[Arm]) -> dict[str, float]:
    """Recording seconds per performer of a calibration set (each take counted once: its longest arm)."""
    per_take: dict[tuple[str, str], float] = {}
    for a in arms:
        key = (str(a.labels.get("performer", "")), a.labels["take"])
        per_take[key] = max(per_take.get(key, 0.0), len(a) / frame_rate(a))
    out: dict[str, float] = {}
    for (p, _), s in per_take.items():
        out[p] = out.get(p, 0.0) + s
    return out


def _cond(s: float) -> str:
    return f"s{s:g}"


def run(mocap_dirs, out: Path, seconds=SECONDS, fold_names=None, epochs: int | None = None,
        max_frames: int | None = None, personalise_seed: int = 0, split_by: str = "take", adapt: str = "all",
        lr: float | None = None, models_from: Path | None = None, log=sys.stderr) -> dict:
    """Train each fold's unseen model, personalise it on each calibration length (the default
    :class:`~training.personalise.PersonaliseConfig`, its ``seed`` = ``personalise_seed``: the fine-tuning's
    held-out blocks and batch order; ``adapt`` / ``lr``: which parameters move and how fast), measure on half B (the
    halves: :func:`training.ceiling_study.take_halves` ``by=split_by``); returns the report (also
    ``<out>/calibration.json``), prints the ``name=value`` lines and the table. ``models_from``: another run's
    ``--out`` with the same training settings, whose unseen fold models are copied instead of trained again."""
    import torch

    from armnet import model as armodel
    from training import default_model as dm
    from training.personalise import PersonaliseConfig, personalise

    torch.set_num_threads(1)
    epochs = dm.FOLD_EPOCHS if epochs is None else epochs
    max_frames = dm.FOLD_MAX_FRAMES if max_frames is None else max_frames
    out = Path(out)
    (out / "errors").mkdir(parents=True, exist_ok=True)
    (out / "models").mkdir(parents=True, exist_ok=True)
    arms = data.with_up_all(crossval.load_arms(mocap_dirs, log=log), dm.UP)  # as crossval_figures
    every = crossval.folds(arms)
    by_key = {f"{f.protocol}:{f.name}": f for f in every}
    if fold_names:
        unknown = [k for k in fold_names if k not in by_key]
        if unknown:
            raise SystemExit(f"calibration_study: unknown folds {unknown} (known: {', '.join(by_key)})")
    fold_list = [by_key[k] for k in fold_names] if fold_names else every
    cfg = PersonaliseConfig(seed=personalise_seed, adapt=adapt, **({"lr": lr} if lr else {}))
    report: dict = {"folds": [f"{f.protocol}:{f.name}" for f in fold_list], "epochs": epochs,
                    "max_frames": max_frames, "seconds": [float(s) for s in seconds],
                    "personalise": vars(cfg), "guard_frames": GUARD_FRAMES, "split_by": split_by,
                    "split": {}, "measured": {}}
    if models_from:  # the same training settings (the unseen model reads no half: any --split will do)
        other = json.loads((Path(models_from) / "calibration.json").read_text())
        differ = [k for k in ("epochs", "max_frames") if other.get(k) != report[k]]
        if differ:
            raise SystemExit(f"calibration_study: --models-from {models_from} was run with other {', '.join(differ)}")
        report["models_from"] = str(models_from)
    path = out / "calibration.json"
    if path.exists():  # resume: keep what was measured with the same settings (and its folds)
        old = json.loads(path.read_text())
        if all(old.get(k, "take" if k == "split_by" else None) == report[k]
               for k in ("epochs", "max_frames", "personalise", "guard_frames", "split_by")):
            report["measured"] = old.get("measured", {})
            report["split"] = old.get("split", {})
            report["folds"] = [k for k in old.get("folds", []) if k not in report["folds"]] + report["folds"]
    train_fn = dm.recipe_predictor(seeds=(0,), max_epochs=epochs)
    for fold in fold_list:
        key = f"{fold.protocol}:{fold.name}"
        stem = f"{fold.protocol}_{fold.name}"
        train, test = fold.split(arms)
        half_a, half_b = take_halves(test, split_by)
        calibrated = {str(a.labels.get("performer", "")) for a in half_a}
        report["split"][key] = {
            "A": {"takes": len({a.labels["take"] for a in half_a}), "frames": data.n_frames(half_a)},
            "B": {"takes": len({a.labels["take"] for a in half_b}), "frames": data.n_frames(half_b),
                  "frames_of_performers_in_A": data.n_frames([a for a in half_b
                                                              if str(a.labels.get("performer", "")) in calibrated])},
            "performers": len({str(a.labels.get("performer", "")) for a in test}),
            "performers_in_A": len(calibrated)}
        model_path = out / "models" / f"{stem}_unseen.onnx"
        src_b = np.concatenate([[a.labels["source"]] * len(a) for a in half_b])

        def measure(pred, condition, extra, t0):
            dist = crossval.distances(evaluate.run(pred, half_b))
            np.savez_compressed(out / "errors" / f"{stem}_{condition}.npz", dist=dist.astype(np.float32),
                                source=src_b)
            entry = dict({"fold": key, "condition": condition, "b": ceiling_study._summary(dist)}, **extra)
            entry["seconds_total"] = round(time.time() - t0, 1)
            report["measured"][f"{key}|{condition}"] = entry
            path.write_text(json.dumps(report, indent=1))
            print(f"{key} {condition}: B {entry['b']['n']} frames {entry['b']['mean_cm']:.2f} cm "
                  f"(p95 {entry['b']['p95_cm']:.2f}), {entry['seconds_total']} s", file=log, flush=True)

        t0 = time.time()
        shared = Path(models_from) / "models" / model_path.name if models_from else None
        if not model_path.exists() and shared is not None and shared.exists():
            shutil.copyfile(shared, model_path)
        if not model_path.exists() or f"{key}|unseen" not in report["measured"]:
            tarms, _ = ceiling_study.training_set("unseen", train, half_a, half_b, max_frames)
            pred = (armodel.OnnxPredictor(model_path) if model_path.exists()
                    else train_fn([replace(a, labels=dict(a.labels)) for a in tarms], model_path))
            measure(pred, "unseen", {"train_frames": data.n_frames(tarms)}, t0)
        guard = crossval.cap_frames(train, GUARD_FRAMES, np.random.default_rng(1))
        reference = (guard, [np.ones(len(a), bool) for a in guard],
                     f"{data.n_frames(guard)} frames of the fold's training arms (cap_frames, rng 1)")
        for s in seconds:
            condition = _cond(s)
            if f"{key}|{condition}" in report["measured"] and (out / "errors" / f"{stem}_{condition}.npz").exists():
                continue
            t0 = time.time()
            calib = calibration_arms(half_a, s)
            rep = personalise(model_path, calib, out / "models" / f"{stem}_{condition}.onnx", cfg=cfg,
                              reference=reference, progress=False)
            per = seconds_per_performer(calib)
            measure(armodel.OnnxPredictor(rep["model"]), condition, {
                "calib_frames": data.n_frames(calib), "calib_arms": len(calib), "calib_performers": len(per),
                "calib_seconds_per_performer_min": round(min(per.values()), 2),
                "calib_seconds_total": round(sum(per.values()), 2),
                "personalise_seconds": rep["seconds"], "epochs": rep["training"]["fine_tune"]["epochs"],
                "kept_original": rep["training"]["fine_tune"]["kept_original"],
                "held_out_calib_cm": {k: v["with_ik"]["mean_cm"]
                                      for k, v in rep["errors"]["held_out_takes"].items()},
                "guard_increase_cm": rep["errors"]["forgetting_guard"]["increase_cm"]}, t0)
    return ceiling_study.write_report(report, path, figure_lines(report, out), markdown(report, out),
                                      out / "calibration.md")


def _conditions(report: dict) -> list[str]:
    lengths = {float(e["condition"][1:]) for e in report["measured"].values() if e["condition"] != "unseen"}
    return ["unseen"] + [_cond(s) for s in sorted(lengths)]


def _errors(report: dict, out: Path) -> dict:
    """``{(fold key, condition): (distances m, sources)}`` (:func:`training.ceiling_study.load_errors`)."""
    return ceiling_study.load_errors(report, out)


def _folds_with(report: dict, protocol: str, condition: str) -> list[str]:
    return [k for k in report["folds"] if k.startswith(protocol + ":") and f"{k}|{condition}" in report["measured"]]


def figure_lines(report: dict, out: Path) -> list[str]:
    """``calib_<crossval.print_figures line>`` per condition (``_s<S>``, ``_unseen``), pooled over the folds that
    have it, then ``calib_personalise_seconds_<protocol>_s<S>`` (mean per call) and ``calib_guard_increase_cm_...``."""
    errors = _errors(report, out)
    lines = []
    for c in _conditions(report):
        summary = ceiling_study.summarise(report, errors, c)
        buf = io.StringIO()
        crossval.print_figures(summary, suffix=f"_{c}", file=buf)
        lines += ["calib_" + x for x in buf.getvalue().splitlines()]
        for protocol in summary:
            entries = [report["measured"][f"{k}|{c}"] for k in _folds_with(report, protocol, c)]
            lines.append(f"calib_folds_{protocol}_{c}={len(entries)}")
            if c != "unseen":
                lines.append(f"calib_personalise_seconds_{protocol}_{c}="
                             f"{np.mean([e['personalise_seconds'] for e in entries]):.1f}")
                lines.append(f"calib_guard_increase_cm_{protocol}_{c}="
                             f"{np.mean([e['guard_increase_cm'] for e in entries]):.2f}")
    return lines


def markdown(report: dict, out: Path) -> str:
    """Per fold: the halves, the unseen model and each S's personalised model on half B, mean (p95) cm; pooled rows
    per protocol (each B frame once, over the folds measured); then per fold and S the calibration frames, the
    personalise wall time and the forgetting guard's change."""
    errors = _errors(report, out)
    conds = _conditions(report)
    head = ["fold", "A takes (frames)", "B takes (frames)", "unseen on B"] + [f"{c[1:]} s on B" for c in conds[1:]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(x):
        return f"{x['mean_cm']:.2f} ({x['p95_cm']:.1f})" if x else "-"

    summaries = {c: ceiling_study.summarise(report, errors, c) for c in conds}
    for key in report["folds"]:
        protocol, name = key.split(":")
        sp = report["split"].get(key)
        if not sp:
            continue
        row = [f"{protocol} {name}", f"{sp['A']['takes']} ({sp['A']['frames']})",
               f"{sp['B']['takes']} ({sp['B']['frames']})"]
        row += [cell(summaries[c].get(protocol, {}).get("per_fold", {}).get(name)) for c in conds]
        lines.append("| " + " | ".join(row) + " |")
    for protocol in GOALS_CM:
        n_all = sum(k.startswith(protocol + ":") for k in report["folds"])
        base = _folds_with(report, protocol, "unseen")
        if not base:
            continue
        row = [f"**{protocol.upper()} pooled** (goal {GOALS_CM[protocol]:.1f}; {len(base)} of {n_all} folds)", "", ""]
        for c in conds:
            s = summaries[c].get(protocol)
            row.append(cell(s["overall"]) if s and _folds_with(report, protocol, c) == base else "-")
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Calibration set (recording seconds in all / frames, both arms) / personalise wall time (s) / "
              "forgetting guard change (cm):", "", "| fold | " + " | ".join(f"{c[1:]} s" for c in conds[1:]) + " |",
              "|" + "---|" * len(conds)]
    for key in report["folds"]:
        row = [key.replace(":", " ")]
        for c in conds[1:]:
            e = report["measured"].get(f"{key}|{c}")
            row.append(f"{e['calib_seconds_total']:.0f} s / {e['calib_frames']} / {e['personalise_seconds']:.0f} s / "
                       f"{e['guard_increase_cm']:+.2f}" + (" (original kept)" if e["kept_original"] else "")
                       if e else "-")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def over_seeds(outs) -> str:
    """One table of several runs (their ``--out`` folders, e.g. ``--personalise-seed`` 0 and 1): per condition the
    LOPO and LOSO pooled half-B mean (p95) cm of each run and their mean, over the folds every run measured."""
    runs = []
    for o in outs:
        report = json.loads((Path(o) / "calibration.json").read_text())
        errors = _errors(report, Path(o))
        conds = _conditions(report)
        runs.append((report, {c: ceiling_study.summarise(report, errors, c) for c in conds}))
    conds = [c for c in _conditions(runs[0][0]) if all(c in r[1] for r in runs)]
    seeds = [str(r[0]["personalise"]["seed"]) for r in runs]
    protocols = [p for p in GOALS_CM if all(r[1]["unseen"].get(p) for r in runs)]
    head = (["condition"] + [f"{p.upper()} seed {s}" for p in protocols for s in seeds]
            + [f"{p.upper()} mean over seeds (p95)" for p in protocols])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in conds:
        if not all(r[1][c].get(p) for r in runs for p in protocols):
            continue
        cells = [f"{r[1][c][p]['overall']['mean_cm']:.2f} ({r[1][c][p]['overall']['p95_cm']:.1f})"
                 for p in protocols for r in runs]
        cells += [f"{np.mean([r[1][c][p]['overall']['mean_cm'] for r in runs]):.3f} "
                  f"({np.mean([r[1][c][p]['overall']['p95_cm'] for r in runs]):.2f})" for p in protocols]
        lines.append(f"| {'unseen' if c == 'unseen' else c[1:] + ' s'} | " + " | ".join(cells) + " |")
    lines += ["", "Per fold, mean cm on half B averaged over the runs:", "",
              "| fold | " + " | ".join("unseen" if c == "unseen" else f"{c[1:]} s" for c in conds) + " |",
              "|" + "---|" * (len(conds) + 1)]
    for key in runs[0][0]["folds"]:
        protocol, name = key.split(":")
        vals = []
        for c in conds:
            got = [r[1][c].get(protocol, {}).get("per_fold", {}).get(name) for r in runs]
            vals.append(f"{np.mean([g['mean_cm'] for g in got]):.2f}" if all(got) else "-")
        lines.append(f"| {protocol} {name} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = ceiling_study.study_parser("python -m training.calibration_study", __doc__, "out/calib")
    p.add_argument("--seconds", nargs="+", type=float, default=list(SECONDS),
                   help="calibration lengths per performer (default: 2 10 30 60)")
    p.add_argument("--personalise-seed", type=int, default=0,
                   help="PersonaliseConfig.seed (default 0, the default config): a variance check of the fine-tuning")
    p.add_argument("--adapt", default="all", choices=["all", "bias", "last"],
                   help="PersonaliseConfig.adapt: which parameters move (default all, the default config)")
    p.add_argument("--lr", type=float, help="PersonaliseConfig.lr (default 1e-3, the default config)")
    p.add_argument("--models-from", metavar="OUT",
                   help="copy the unseen fold models of this earlier run (same --epochs and --max-frames)")
    p.add_argument("--table", action="store_true", help="print the lines and table of <out> again; no training")
    a = p.parse_args(argv)
    if a.over_seeds:
        print(over_seeds(a.over_seeds))
        return 0
    if a.table:
        report = json.loads((Path(a.out) / "calibration.json").read_text())
        for line in figure_lines(report, Path(a.out)):
            print(line)
        print(markdown(report, Path(a.out)))
        return 0
    if not a.mocap:
        raise SystemExit("calibration_study: give --mocap DIR (or set ARMNET_MOCAP_DIR)")
    run([a.mocap, a.mocap_extra], Path(a.out), tuple(a.seconds), a.folds or None, a.epochs, a.max_frames,
        a.personalise_seed, a.split, a.adapt, a.lr, a.models_from)
    return 0


if __name__ == "__main__":
    sys.exit(main())
