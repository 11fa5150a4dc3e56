"""A ceiling study: how good is the recipe on a held-out group when it HAS seen some of that group's takes?

``python -m training.ceiling_study --mocap DIR --mocap-extra DIR --out out/ceiling [--seeds 0] [--epochs 6]
[--max-frames 20000] [--conditions unseen seen seen_weighted in_sample] [--folds PROTOCOL:NAME ...]
[--split take|content]``

For every fold of :func:`training.crossval.folds` (the benchmark's five LOPO and three LOSO folds) the held-out
group's arms are split by TAKE (``--split content``: by whole (performer, content) units) into two halves A and B
(:func:`take_halves`), and the v5 recipe is trained as the
benchmark protocol trains it (``benchmarks/bench_accuracy.py``, :func:`training.default_model.crossval_figures`:
:func:`training.default_model.recipe_predictor`, ``FOLD_EPOCHS`` epochs, ``FOLD_MAX_FRAMES`` real training frames
plus the recipe's augmented copy, the cap drawn by :func:`training.crossval.cap_frames` with rng 0) on four training
sets (:data:`CONDITIONS`), each measured on half B only (IK elbow error, every B frame once, through the exported
ONNX file):

- ``unseen``: the fold's training arms (the group held out): the benchmark's fold model, the paired baseline;
- ``seen``: the training arms and half A, capped together to the budget (A keeps the same share as every arm);
- ``seen_weighted``: ALL of half A, the training arms capped to fill the rest of the budget but never below half of
  it (so a half larger than half the budget makes the training set larger than the budget);
- ``in_sample``: ALL of half B, the training arms and half A capped to fill the rest (same rule): every measured
  frame was a training frame (bar the recipe's validation blocks), a bound on what the inputs allow at this size.

``--seeds`` are the members' seeds as in ``python -m training ablation`` (default 0, the benchmark's one member of
each kind); a seed set is another run with another ``--out``. ``--max-frames`` is the benchmark's real-frame budget
(``bench_accuracy.py --max-frames``; the augmented copies come on top; 0: every frame, where ``seen`` and
``seen_weighted`` are the same training set and ``in_sample`` trains on every arm). Progress goes to stderr; ``name=value`` lines
(:func:`training.crossval.print_figures` with the condition as suffix, ``..._b`` for "measured on half B") and the
markdown table to stdout and ``<out>/ceiling.md``; ``<out>/ceiling.json`` (resumable: conditions already measured
with the same settings are kept) and the per-frame errors ``<out>/errors/<protocol>_<fold>_<condition>.npz``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from training import crossval, data, evaluate
from training.crossval import GOALS_CM
from training.data import Arm

CONDITIONS: dict[str, str] = {
    "unseen": "training arms only (the benchmark's fold model)",
    "seen": "training arms + half A, capped together",
    "seen_weighted": "all of half A + training arms capped to the rest (>= half the budget)",
    "in_sample": "all of half B + training arms and half A capped to the rest (>= half the budget)",
}
SPLITS = ("take", "content")  # take_halves's units


def _natural(text: str) -> list:
    """Sort key that orders the numbers inside names by value (trial2 before trial10)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def take_halves(arms: list[Arm], by: str = "take") -> tuple[list[Arm], list[Arm]]:
    """(half A, half B) of a held-out group's arms, split by take (both arms of a take, right and mirrored left,
    on the same side): the takes ordered by (performer, content, take name), numbers by value, then dealt
    alternately to A and B, so every performer and every content of the group lands on both sides when it has two
    takes or more, and an odd count puts its extra take in A or B in turn. ``by="content"`` deals whole
    (performer, content) units instead (all of a performer's takes of one content on one side: B's motions are
    then never seen from this performer, only from others; CMU trials are one take each, so the same split).
    Deterministic; covers every arm."""
    if by not in SPLITS:
        raise ValueError(f"unknown split {by!r} (known: {', '.join(SPLITS)})")
    units: dict[tuple, tuple] = {}
    unit_of = {}
    for a in arms:
        lab = a.labels
        unit = (lab["take"],) if by == "take" else (str(lab.get("performer", "")), str(lab.get("content", "")))
        unit_of[id(a)] = unit
        units.setdefault(unit, (_natural(str(lab.get("performer", ""))), _natural(str(lab.get("content", ""))),
                                _natural(lab["take"] if by == "take" else "")))
    order = sorted(units, key=lambda u: units[u])
    in_a = {u for i, u in enumerate(order) if i % 2 == 0}
    return [a for a in arms if unit_of[id(a)] in in_a], [a for a in arms if unit_of[id(a)] not in in_a]


def training_set(condition: str, train: list[Arm], half_a: list[Arm], half_b: list[Arm],
                 max_frames: int | None) -> tuple[list[Arm], int]:
    """(training arms, frames of the group's kept-whole half) of ``condition`` (:data:`CONDITIONS`); the cap is
    :func:`training.crossval.cap_frames` with rng 0, as :func:`training.crossval.run_folds` draws it."""

    def cap(arms, n):
        return crossval.cap_frames(arms, n, np.random.default_rng(0))

    if condition == "unseen":
        return cap(train, max_frames), 0
    if condition == "seen":
        return cap(train + half_a, max_frames), 0
    if condition not in ("seen_weighted", "in_sample"):
        raise ValueError(f"unknown condition {condition!r} (known: {', '.join(CONDITIONS)})")
    whole, rest = (half_a, train) if condition == "seen_weighted" else (half_b, train + half_a)
    n_whole = data.n_frames(whole)
    budget = None if not max_frames else max(max_frames - n_whole, max_frames // 2)
    return whole + cap(rest, budget), n_whole


def _summary(dist: np.ndarray) -> dict:
    from armnet.metrics import error_summary

    return error_summary(dist)


def summarise(report: dict, errors: dict, condition: str) -> dict:
    """:func:`training.crossval.summarise`'s shape (``{protocol: {"overall", "per_source", "per_fold"}}``) of one
    condition's half-B errors (``errors[(fold key, condition)] = (distances m, sources)``), each B frame once."""
    out: dict = {}
    for protocol in ("lopo", "loso"):
        keys = [k for k in report["folds"] if k.startswith(protocol + ":") and (k, condition) in errors]
        if not keys:
            continue
        dist = np.concatenate([errors[(k, condition)][0] for k in keys])
        src = np.concatenate([errors[(k, condition)][1] for k in keys])
        out[protocol] = {"overall": _summary(dist),
                         "per_source": {s: _summary(dist[src == s]) for s in sorted(set(src.tolist()))},
                         "per_fold": {k.split(":")[1]: _summary(errors[(k, condition)][0]) for k in keys}}
    return out


def gap_closed(unseen_cm: float, other_cm: float, goal_cm: float) -> float:
    """The share of the unseen model's distance to the goal that another model closes (1: reaches the goal;
    > 1: beyond it; negative: worse than unseen); NaN when the unseen model already meets the goal."""
    return (unseen_cm - other_cm) / (unseen_cm - goal_cm) if unseen_cm > goal_cm else float("nan")


def run(mocap_dirs, out: Path, conditions=tuple(CONDITIONS), fold_names=None, epochs: int | None = None,
        max_frames: int | None = None, seeds=(0,), split_by: str = "take", log=sys.stderr) -> dict:
    """Train and measure ``conditions`` on the folds named ``fold_names`` (``protocol:name``; None: every fold),
    the held-out groups split by :func:`take_halves` ``by=split_by``;
    returns the report (also ``<out>/ceiling.json``), prints the ``name=value`` lines and the table."""
    import torch

    from training import default_model as dm

    torch.set_num_threads(1)
    epochs = dm.FOLD_EPOCHS if epochs is None else epochs
    max_frames = dm.FOLD_MAX_FRAMES if max_frames is None else max_frames
    out = Path(out)
    (out / "errors").mkdir(parents=True, exist_ok=True)
    arms = data.with_up_all(crossval.load_arms(mocap_dirs, log=log), dm.UP)  # as crossval_figures
    fold_list = [f for f in crossval.folds(arms) if fold_names is None or f"{f.protocol}:{f.name}" in fold_names]
    report: dict = {"folds": [f"{f.protocol}:{f.name}" for f in fold_list], "epochs": epochs,
                    "max_frames": max_frames, "seeds": list(seeds), "split_by": split_by, "conditions": CONDITIONS,
                    "split": {},
                    "measured": {}}
    path = out / "ceiling.json"
    if path.exists():  # resume: keep what was measured with the same settings
        old = json.loads(path.read_text())
        if all(old.get(k, "take" if k == "split_by" else None) == report[k]
               for k in ("epochs", "max_frames", "seeds", "split_by")):
            report["measured"] = old.get("measured", {})
    train_fn = dm.recipe_predictor(seeds=tuple(seeds), max_epochs=epochs)
    for fold in fold_list:
        key = f"{fold.protocol}:{fold.name}"
        train, test = fold.split(arms)
        half_a, half_b = take_halves(test, split_by)
        report["split"][key] = {h: {"takes": sorted({a.labels["take"] for a in x}, key=_natural),
                                    "frames": data.n_frames(x)} for h, x in (("A", half_a), ("B", half_b))}
    for condition in conditions:
        for fold in fold_list:
            key = f"{fold.protocol}:{fold.name}"
            stem = f"{fold.protocol}_{fold.name}_{condition}"
            if f"{key}|{condition}" in report["measured"] and (out / "errors" / f"{stem}.npz").exists():
                continue
            t0 = time.time()
            train, test = fold.split(arms)
            half_a, half_b = take_halves(test, split_by)
            tarms, n_whole = training_set(condition, train, half_a, half_b, max_frames)
            tarms = [replace(a, labels=dict(a.labels)) for a in tarms]
            pred = train_fn(tarms, out / "models" / f"{stem}.onnx")
            res_b = evaluate.run(pred, half_b)
            dist = crossval.distances(res_b)
            src = np.concatenate([[r.arm.labels["source"]] * len(r.arm) for r in res_b])
            np.savez_compressed(out / "errors" / f"{stem}.npz", dist=dist.astype(np.float32), source=src)
            entry = {"fold": key, "condition": condition, "train_frames": data.n_frames(tarms),
                     "group_frames_in_training": sum(len(a) for a in tarms if a.labels[fold.key] in fold.held_out),
                     "group_half_kept_whole_frames": n_whole, "b": _summary(dist)}
            if condition == "unseen":  # the benchmark fold figure on every held-out frame (a check of the protocol)
                entry["all_held_out"] = _summary(np.concatenate([dist, crossval.distances(evaluate.run(pred, half_a))]))
            entry["seconds"] = round(time.time() - t0)
            report["measured"][f"{key}|{condition}"] = entry
            print(f"{key} {condition}: {entry['train_frames']} training frames ({entry['group_frames_in_training']} "
                  f"of the group), B {entry['b']['n']} frames {entry['b']['mean_cm']:.2f} cm, {entry['seconds']} s",
                  file=log, flush=True)
            path.write_text(json.dumps(report, indent=1))
    errors = load_errors(report, out)
    for condition in CONDITIONS:
        summary = summarise(report, errors, condition)
        if summary:
            crossval.print_figures(summary, suffix=f"_{condition}_b")
    return write_report(report, path, gap_lines(report, errors), markdown(report, errors), out / "ceiling.md")


def write_report(report: dict, path: Path, lines, table: str, table_path: Path) -> dict:
    """A study's last step: ``report`` as json to ``path``, the ``name=value`` ``lines`` and the markdown ``table``
    to stdout, the table to ``table_path``; returns ``report``."""
    path.write_text(json.dumps(report, indent=1))
    for line in lines:
        print(line)
    table_path.write_text(table)
    print(table)
    return report


def load_errors(report: dict, out: Path) -> dict:
    """``{(fold key, condition): (distances m, sources)}`` of every measured entry of ``report``."""
    errors = {}
    for entry in report["measured"].values():
        if entry["fold"] not in report["folds"]:
            continue
        protocol, name = entry["fold"].split(":")
        z = np.load(Path(out) / "errors" / f"{protocol}_{name}_{entry['condition']}.npz")
        errors[(entry["fold"], entry["condition"])] = (z["dist"].astype(float), z["source"])
    return errors


def gap_lines(report: dict, errors: dict) -> list[str]:
    """``gap_closed_<protocol>_<condition>[_fold_<fold>]=share`` of the unseen model's distance to the goal on
    half B, per fold and pooled."""
    lines = []
    summaries = {c: summarise(report, errors, c) for c in CONDITIONS}
    for protocol, goal in GOALS_CM.items():
        base = summaries["unseen"].get(protocol)
        if not base:
            continue
        for c in ("seen", "seen_weighted", "in_sample"):
            s = summaries[c].get(protocol)
            if not s:
                continue
            if len(s["per_fold"]) == len(base["per_fold"]):
                lines.append(f"gap_closed_{protocol}_{c}="
                             f"{gap_closed(base['overall']['mean_cm'], s['overall']['mean_cm'], goal):.2f}")
            for f, v in s["per_fold"].items():
                lines.append(f"gap_closed_{protocol}_{c}_fold_{f}="
                             f"{gap_closed(base['per_fold'][f]['mean_cm'], v['mean_cm'], goal):.2f}")
    return lines


def _share(x: float) -> str:
    return "(unseen meets the goal)" if np.isnan(x) else f"{x:.0%}"


def markdown(report: dict, errors: dict) -> str:
    """Per fold: the halves' takes and frames, each condition's mean (p95) cm on half B, the share of the unseen
    model's gap to the goal that ``seen`` and ``seen_weighted`` close; then the pooled rows (each B frame once) and
    the per-source rows; then the training frames of every condition."""
    conds = [c for c in CONDITIONS if any(k[1] == c for k in errors)]
    closing = [c for c in ("seen", "seen_weighted") if c in conds and "unseen" in conds]
    head = (["fold", "A takes (frames)", "B takes (frames)"] + [f"{c} on B" for c in conds]
            + [f"gap closed: {c}" for c in closing])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(x):
        return f"{x['mean_cm']:.2f} ({x['p95_cm']:.1f})" if x else "-"

    summaries = {c: summarise(report, errors, c) for c in conds}
    for key in report["folds"]:
        protocol, name = key.split(":")
        sp = report["split"][key]
        row = [f"{protocol} {name}", f"{len(sp['A']['takes'])} ({sp['A']['frames']})",
               f"{len(sp['B']['takes'])} ({sp['B']['frames']})"]
        per = {c: summaries[c].get(protocol, {}).get("per_fold", {}).get(name) for c in conds}
        row += [cell(per[c]) for c in conds]
        for c in closing:
            ok = per[c] and per["unseen"]
            row.append(_share(gap_closed(per["unseen"]["mean_cm"], per[c]["mean_cm"], GOALS_CM[protocol]))
                       if ok else "-")
        lines.append("| " + " | ".join(row) + " |")
    for protocol in ("lopo", "loso"):
        n_folds = sum(k.startswith(protocol + ":") for k in report["folds"])
        pooled = {c: summaries[c].get(protocol) for c in conds}
        pooled = {c: s if s and len(s["per_fold"]) == n_folds else None for c, s in pooled.items()}
        if not any(pooled.values()):
            continue
        row = [f"**{protocol.upper()} pooled** (goal {GOALS_CM[protocol]:.1f})", "", ""]
        row += [cell(pooled[c]["overall"] if pooled[c] else None) for c in conds]
        for c in closing:
            ok = pooled[c] and pooled["unseen"]
            row.append(_share(gap_closed(pooled["unseen"]["overall"]["mean_cm"], pooled[c]["overall"]["mean_cm"],
                                         GOALS_CM[protocol])) if ok else "-")
        lines.append("| " + " | ".join(row) + " |")
        if protocol == "lopo":
            for src in next(s for s in pooled.values() if s)["per_source"]:
                row = [f"LOPO {src} (pooled)", "", ""]
                row += [cell(pooled[c]["per_source"].get(src) if pooled[c] else None) for c in conds]
                row += ["" for _ in closing]
                lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Training frames (real frames; the recipe adds one augmented copy each) / of them the held-out "
              "group's:", "", "| fold | " + " | ".join(conds) + " |", "|" + "---|" * (len(conds) + 1)]
    for key in report["folds"]:
        row = [key.replace(":", " ")]
        for c in conds:
            e = report["measured"].get(f"{key}|{c}")
            row.append(f"{e['train_frames']} / {e['group_frames_in_training']}" if e else "-")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def over_seeds(outs) -> str:
    """One table of several runs (their ``--out`` folders) that differ only in their seeds: per condition the LOPO and
    LOSO pooled half-B mean (p95) cm of each run and their mean, then the per-fold means averaged over the runs and
    the share of the unseen gap to the goal those averages close."""
    runs = []
    for o in outs:
        report = json.loads((Path(o) / "ceiling.json").read_text())
        errors = load_errors(report, Path(o))
        runs.append((report, {c: summarise(report, errors, c) for c in CONDITIONS}))
    conds = [c for c in CONDITIONS if all(r[1][c] for r in runs)]
    seeds = ["+".join(map(str, r[0]["seeds"])) for r in runs]
    protocols = [p for p in GOALS_CM if all(p in r[1][c] for r in runs for c in conds)]  # runs of some folds only
    head = (["condition"] + [f"{p.upper()} seed {s}" for p in protocols for s in seeds]
            + [f"{p.upper()} mean over seeds (p95)" for p in protocols])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in conds:
        cells = [f"{r[1][c][p]['overall']['mean_cm']:.2f} ({r[1][c][p]['overall']['p95_cm']:.1f})"
                 for p in protocols for r in runs]
        cells += [f"{np.mean([r[1][c][p]['overall']['mean_cm'] for r in runs]):.3f} "
                  f"({np.mean([r[1][c][p]['overall']['p95_cm'] for r in runs]):.2f})" for p in protocols]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    folds = runs[0][0]["folds"]
    lines += ["", "Per fold, mean cm on half B averaged over the seeds (gap closed against unseen):", "",
              "| fold | " + " | ".join(conds) + " |", "|" + "---|" * (len(conds) + 1)]
    for key in folds:
        protocol, name = key.split(":")
        mean = {c: float(np.mean([r[1][c][protocol]["per_fold"][name]["mean_cm"] for r in runs])) for c in conds}
        cells = []
        for c in conds:
            share = "" if c == "unseen" else f" ({_share(gap_closed(mean['unseen'], mean[c], GOALS_CM[protocol]))})"
            cells.append(f"{mean[c]:.2f}{share}")
        lines.append(f"| {protocol} {name} | " + " | ".join(cells) + " |")
    for src in runs[0][1]["unseen"].get("lopo", {}).get("per_source", {}):
        mean = {c: float(np.mean([r[1][c]["lopo"]["per_source"][src]["mean_cm"] for r in runs])) for c in conds}
        p95 = {c: float(np.mean([r[1][c]["lopo"]["per_source"][src]["p95_cm"] for r in runs])) for c in conds}
        lines.append(f"| LOPO {src} (pooled; mean (p95)) | "
                     + " | ".join(f"{mean[c]:.2f} ({p95[c]:.1f})" for c in conds) + " |")
    return "\n".join(lines) + "\n"


def study_parser(prog: str, doc: str | None, out: str) -> argparse.ArgumentParser:
    """The options every half-A / half-B fold study shares (this one, :mod:`training.calibration_study`): the
    mocap folders, ``--out``, the benchmark's training size, the folds, the halves' unit and ``--over-seeds``."""
    import os

    p = argparse.ArgumentParser(prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    p.add_argument("--mocap-extra", default=os.environ.get("ARMNET_MOCAP_EXTRA_DIR"))
    p.add_argument("--out", default=out)
    p.add_argument("--epochs", type=int, help="most epochs per network (default: the benchmark's FOLD_EPOCHS)")
    p.add_argument("--max-frames", type=int,
                   help="real training frames per model (default: the benchmark's FOLD_MAX_FRAMES)")
    p.add_argument("--folds", nargs="*", metavar="PROTOCOL:NAME", help="default: every LOPO and LOSO fold")
    p.add_argument("--split", choices=SPLITS, default="take",
                   help="the halves' unit: takes (default) or whole (performer, content) units")
    p.add_argument("--over-seeds", nargs="+", metavar="OUT",
                   help="print one table of finished runs (their --out folders) that differ in their seeds; no training")
    return p


def main(argv=None) -> int:
    p = study_parser("python -m training.ceiling_study", __doc__, "out/ceiling")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="the members' seeds (default: 0)")
    p.add_argument("--conditions", nargs="+", choices=list(CONDITIONS), default=list(CONDITIONS))
    a = p.parse_args(argv)
    if a.over_seeds:
        print(over_seeds(a.over_seeds))
        return 0
    if not a.mocap:
        raise SystemExit("ceiling_study: give --mocap DIR (or set ARMNET_MOCAP_DIR)")
    run([a.mocap, a.mocap_extra], Path(a.out), a.conditions, a.folds or None, a.epochs, a.max_frames, tuple(a.seeds),
        a.split)
    return 0


if __name__ == "__main__":
    sys.exit(main())
