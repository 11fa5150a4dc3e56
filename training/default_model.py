"""The shipped default model: one recipe, one command (``python -m training train-default --mocap DIR``).

Trained on every BVH file of the mocap folders (through :mod:`armnet.mocap`); its figures are the recipe's own
leave-one-performer-out and leave-one-source-out folds (retrained per fold, measured on what each fold never saw),
which go into the file's metadata and a JSON report beside it.
"""

from __future__ import annotations

import json
import time

import numpy as np
from dataclasses import replace
from pathlib import Path

from armnet import features as feats
from armnet import model as armodel

from training import data, evaluate, pipeline
from training.data import CleanReport
from training.nets import Ensemble, FirstInputs, SomeInputs
from training.train import plot_curves

KIND = "window"
FRAME_MEMBERS = True               # add per-frame (hand6d) members: they generalise better across sources
HELD_OUT: tuple[str, ...] = ()     # performer groups kept out of the shipped model (none: its figures are the folds')
AUGMENT: dict = {"sensors": 1}    # one augmented copy per arm: remounted sensors, room error, 30-120 Hz, proportions
SEEDS = (0, 1)                     # two window and two per-frame members, averaged inside one ONNX graph
MAX_EPOCHS = 12                    # bounded: about 3 minutes on two idle cores
MAX_FRAMES = None                  # all training frames (an int caps them, every take keeping its share)
LAGS_S = None                      # None: armnet.features.DEFAULT_LAGS_S
MIXTURE = 0                        # > 0: that many swivel hypotheses per member (training.nets.SwivelMixture)
LOSS = "flex"                      # training.train.TrainConfig.loss: flexed arms weigh more
ARCH = "mlp"                       # the window members' network (training.nets.ARCHS: "mlp", "conv", "gru")
HIDDEN = None                      # None: the window kind's hidden sizes (training.pipeline.KINDS)
BALANCE = "source"                 # an arm label: its values weigh equally (training.pipeline.balanced) ...
BALANCE_POWER = 0.5                # ... only partly: a source weighs as sqrt(its patterns) (v3: as its patterns)
ARM_FRAME = False                  # True: inputs gain the hand rotation in the arm's swivel frame (6 columns)
VAL_PERFORMERS = 0.0               # > 0: that share of frames, as whole performers, validates (picks the best epoch)
TRAIN: dict = {"input_noise": 0.1}  # training.train.TrainConfig fields: Gaussian noise of 0.1 sd on the normalised
                                    # inputs in training (v5; v4 none): better on other sources, same on performers
CONTEXT: tuple[str, ...] = ()      # per-frame context inputs (armnet.features CONTEXT: "up", "other_hand"); none in v5
UP = "start"                       # the "up" context's definition in mocap (training.data.with_up_all)
CONTEXT_MEMBERS = "both"           # which members read the context inputs: "both", "window" or "frame"
CONTEXT_NOISE: float | None = None  # training input noise on the context columns (None: TRAIN's input_noise)
NAME = "armnet-default-window-v5"
FOLD_EPOCHS = 6                    # the recipe's LOPO/LOSO folds at benchmark size (crossval_figures, bench_accuracy)
FOLD_MAX_FRAMES = 20000            # real training frames per fold (both arms), plus the recipe's augmented copies


def train_recipe(train_arms, seeds=SEEDS, augment=None, max_epochs: int | None = None, progress: bool = True,
                 frame_members: bool = FRAME_MEMBERS, desc: str = "default model", lags_s=LAGS_S,
                 mixture: int = MIXTURE, loss: str = LOSS, arch: str = ARCH, hidden=HIDDEN, balance=BALANCE,
                 balance_power: float = BALANCE_POWER, train: dict | None = None, frame_hidden=None,
                 val_performers: float = VAL_PERFORMERS, context=CONTEXT, up: str = UP,
                 context_members: str = CONTEXT_MEMBERS, context_noise: float | None = CONTEXT_NOISE,
                 arm_frame: bool = ARM_FRAME):
    """The default model's recipe on ``train_arms``: the ``window`` ensemble (one member per seed, ``arch``
    networks of ``hidden`` sizes) plus, with ``frame_members``, as many per-frame MLP members (``frame_hidden``
    sizes; None: the kind's); ``max_epochs`` shortens training (benchmarks). ``train``:
    :class:`training.train.TrainConfig` fields for both kinds (``weight_decay``, ``dropout``, ``input_noise``;
    None: the recipe's ``TRAIN``, {}: none); with
    ``val_performers`` > 0, about that share of the training frames, as whole performers
    (:func:`performer_split`), is the validation set that picks each member's best epoch, instead of random
    one-second blocks of every performer. ``context``: per-frame context inputs of both kinds' layouts
    (:mod:`armnet.features`, e.g. ``["up", "other_hand"]``), ``up`` the up vector's definition on the training arms
    (:func:`training.data.with_up_all`; held-out arms need the same); ``context_members`` which members see them
    (``"both"``, ``"window"`` or ``"frame"``; the others read the file's inputs without the context columns);
    ``context_noise``: the training input noise (sd, normalised) on the context columns instead of
    ``input_noise``. ``arm_frame``: both kinds' inputs gain the hand rotation seen from the arm's swivel frame
    (:func:`armnet.features.arm_frame_columns`; not with ``context``). Returns (ensemble, kind, histories,
    summary)."""
    augment = AUGMENT if augment is None else augment
    train_arms = data.with_up_all(train_arms, up)
    config: dict = dict({"max_epochs": max_epochs} if max_epochs else {}, loss=loss,
                        **(TRAIN if train is None else train))
    val_arms = None
    if val_performers > 0:
        train_arms, val_arms = performer_split(train_arms, val_performers, np.random.default_rng(seeds[0]))
    kind = pipeline.get_kind(KIND, tuple(hidden) if hidden else None, mixture=mixture, arch=arch, **config)
    if lags_s is not None:
        kind = replace(kind, layout=(kind.layout[0], kind.layout[1], {"lags_s": [float(x) for x in lags_s]}))
    if arm_frame and context:
        raise ValueError("the recipe's arm_frame and context options are not measured together")
    if arm_frame:
        kind = replace(kind, layout=(kind.layout[0], kind.layout[1], dict(kind.layout[2], arm_frame=True)))
    n_hand = feats.input_size("hand6d")
    noise_cols = ((n_hand, n_hand + 3 * len(context), float(context_noise)),) if context_noise is not None else ()
    with_context = (lambda k: replace(k, layout=(k.layout[0], k.layout[1], dict(k.layout[2], context=list(context))),
                                      config=replace(k.config, noise_columns=noise_cols))
                    ) if context else (lambda k: k)
    if context_members not in ("both", "window", "frame"):
        raise ValueError(f"context_members {context_members!r} is not 'both', 'window' or 'frame'")
    file_kind = with_context(kind)  # the file's layout: context columns when any member reads them
    if context_members != "frame":
        kind = file_kind
    net, hists, summary = pipeline.train_ensemble(kind, train_arms, val_arms=val_arms, seeds=seeds, augment=augment,
                                                  progress=progress, desc=desc, balance=balance,
                                                  balance_power=balance_power)
    if kind is not file_kind:  # window members without the context columns in a layout that has them
        n_base, n_all = feats.input_size("hand6d"), feats.input_size(*file_kind.layout)
        skip = feats.input_size("hand6d", 1, {"context": list(context)})
        net = Ensemble([SomeInputs(m, [*range(n_base), *range(skip, n_all)]) for m in net.members]).eval()
        kind = file_kind
    if frame_members:
        frame_kind = pipeline.get_kind("frame", tuple(frame_hidden) if frame_hidden else None, mixture=mixture,
                                       **config)
        frame_kind = frame_kind if context_members == "window" else with_context(frame_kind)
        if arm_frame:
            frame_kind = replace(frame_kind, layout=("hand6d", 1, {"arm_frame": True}))
        n_frame = feats.input_size(*frame_kind.layout)
        frame_net, frame_hists, frame_summary = pipeline.train_ensemble(
            frame_kind, train_arms, val_arms=val_arms, seeds=seeds, augment=augment, progress=progress,
            desc=f"{desc} (per-frame)", balance=balance, balance_power=balance_power)
        net = Ensemble(list(net.members) + [FirstInputs(m, n_frame) for m in frame_net.members]).eval()
        hists = hists + frame_hists
        summary = dict(summary, shape=net.shape, frame_members=frame_summary,
                       description=f"{kind.description}; averaged with {len(seeds)} per-frame hand6d members")
    if val_arms:
        summary = dict(summary, val_performers=sorted({a.labels["performer"] for a in val_arms}))
    return net, kind, hists, summary


def performer_split(arms, share: float, rng: np.random.Generator):
    """(training arms, validation arms): whole performers, in random order, go to validation until they hold about
    ``share`` of the frames (a performer that would take more than twice that is skipped; the smallest one when
    every one would); at least one performer stays for training."""
    frames: dict[str, int] = {}
    for a in arms:
        frames[a.labels["performer"]] = frames.get(a.labels["performer"], 0) + len(a)
    if len(frames) < 2:
        raise ValueError("a validation set of whole performers needs at least two performers")
    total, chosen, n = sum(frames.values()), [], 0
    for p in rng.permutation(sorted(frames)):
        if n >= share * total:
            break
        if n + frames[p] <= 2 * share * total and len(chosen) < len(frames) - 1:
            chosen.append(p)
            n += frames[p]
    chosen = chosen or [min(frames, key=frames.__getitem__)]
    return ([a for a in arms if a.labels["performer"] not in chosen],
            [a for a in arms if a.labels["performer"] in chosen])


def recipe_predictor(seeds=(0,), augment=None, max_epochs: int | None = None, progress: bool = False, **recipe):
    """``train_fn(train_arms, path) -> OnnxPredictor`` for :func:`training.crossval.run_folds`: the recipe,
    exported to ``path`` and loaded back through armnet (the run-time path)."""

    def train_fn(train_arms, path):
        net, kind, _, summary = train_recipe(train_arms, seeds=seeds, augment=augment, max_epochs=max_epochs,
                                             progress=progress, **recipe)
        summary = dict(summary, performers=sorted({a.labels["performer"] for a in train_arms}))
        return armodel.OnnxPredictor(pipeline.export_kind(net, kind, path, Path(path).stem, train_arms, summary))

    return train_fn


def crossval_figures(every, report_dir: Path, epochs: int = FOLD_EPOCHS, max_frames: int = FOLD_MAX_FRAMES,
                     log=None) -> dict:
    """The recipe's honest figures: retrained per leave-one-performer-out and leave-one-source-out fold at benchmark
    size (:mod:`training.crossval`, the folds ``benchmarks/bench_accuracy.py`` prints), beside the heuristic on the
    same held-out frames; the fold models stay in ``<report_dir>/crossval``. Returns :func:`fold_errors`."""
    import sys

    from training import crossval

    every = data.with_up_all(every, UP)  # the held-out arms' up context as the training arms' (train_recipe)
    fold_list = crossval.folds(every)
    results = crossval.run_folds(every, fold_list, recipe_predictor(seeds=(0,), max_epochs=epochs),
                                 {"heuristic": armodel.HeuristicPredictor()}, max_train_frames=max_frames,
                                 out_dir=Path(report_dir) / "crossval", log=log or sys.stderr)
    return fold_errors(results, epochs, max_frames)


def fold_errors(results, epochs: int = FOLD_EPOCHS, max_frames: int = FOLD_MAX_FRAMES) -> dict:
    """The ``errors`` metadata of fold results (:func:`training.crossval.run_folds`, a model and a ``heuristic``):
    cm with IK, the flat means first (``lopo_mean_cm``, ``loso_p95_cm``, ...), then the protocol and the details."""
    from training import crossval

    model, heuristic = crossval.summarise(results, "model"), crossval.summarise(results, "heuristic")
    out: dict = {f"{p}_{k}_cm": model[p]["overall"][f"{k}_cm"] for p in model for k in ("mean", "p95")}
    out["protocol"] = (f"this recipe retrained per fold (whole performers / whole sources held out), 1 seed, <= {epochs}"
                       f" epochs, <= {max_frames} real training frames + augmented copies; measured on the held-out "
                       f"arms through the exported file (python benchmarks/bench_accuracy.py prints the same folds)")
    out["summary"] = {"model": model, "heuristic": heuristic,
                      "folds": [f"{r.fold.protocol}:{r.fold.name}" for r in results]}
    return out


def train_default(mocap_dirs, out: Path | None = None, report_dir: Path = Path("out/training/default"),
                  held_out=HELD_OUT, seeds=SEEDS, progress: bool = True, folds: bool = True) -> dict:
    """Train and export the default model on every BVH under ``mocap_dirs`` (a folder or a list of folders) but
    the ``held_out`` performers (none by default). Its ``errors`` metadata: with ``folds``, the recipe's
    leave-one-performer-out / leave-one-source-out figures (:func:`crossval_figures`); the held-out groups' errors
    when there are any. Returns the report (also written next to the model)."""
    from training import crossval

    out = Path(out) if out else armodel.default_model_path()
    report_dir = Path(report_dir)
    t0 = time.time()
    clean = CleanReport()
    dirs = [mocap_dirs] if isinstance(mocap_dirs, (str, Path)) else [d for d in mocap_dirs if d]
    every = data.with_up_all(crossval.load_arms(dirs, report=clean), UP)  # held-out groups' up as the training's
    train_arms = [a for a in every if a.labels["performer"] not in held_out]
    test_arms = {g: [a for a in every if a.labels["performer"] == g] for g in held_out}
    if not train_arms:
        raise ValueError(f"{', '.join(map(str, dirs))}: no BVH files to train on")
    train_arms = crossval.cap_frames(train_arms, MAX_FRAMES, np.random.default_rng(0))
    errors: dict = crossval_figures(every, report_dir) if folds else {}
    net, kind, hists, summary = train_recipe(train_arms, seeds=seeds, progress=progress, max_epochs=MAX_EPOCHS)
    performers = sorted({a.labels["performer"] for a in train_arms})
    training = dict(summary, kind=KIND, description=summary.get("description", kind.description),
                    performers=performers,
                    files=len({a.labels["file"] for a in train_arms}), frames_per_arm=sum(len(a) for a in train_arms) // 2,
                    arms="right + mirrored left", held_out=list(held_out), cleaning=clean.as_dict(),
                    sources=sorted({a.labels["source"] for a in train_arms}), max_frames=MAX_FRAMES,
                    command="python -m training train-default --mocap <mocap dir> --mocap-extra <mocap-extra dir>")
    if test_arms:  # measure on the held-out groups through the exported file (the run-time path)
        tmp = report_dir / "candidate.onnx"
        predictor = armodel.OnnxPredictor(pipeline.export_kind(net, kind, tmp, NAME, train_arms, training))
        errors["held_out"] = {}
        for group, arms in test_arms.items():
            res = evaluate.run(predictor, arms)
            errors["held_out"][group] = evaluate.summary(res)
            if res:
                evaluate.plot_arm(res[0], report_dir / f"held_out_{group}.png", f"default model on "
                                  f"{res[0].arm.labels['take']} ({res[0].arm.labels['side']} arm, never seen)")
        tmp.unlink(missing_ok=True)
    path = pipeline.export_kind(net, kind, out, NAME, train_arms, training, errors)
    for i, hist in enumerate(hists):
        plot_curves(hist, report_dir / f"curves_member{i}.png", f"default model member {i}",
                    "mean loss per pattern (radius-weighted swivel SSE/2)")
    report = {"model": out.name, "name": NAME, "training": training, "errors": errors,
              "history": [h.as_dict() for h in hists], "seconds_total": round(time.time() - t0, 1)}
    path.with_suffix(".json").write_text(json.dumps(report, indent=1, sort_keys=True))
    return report
