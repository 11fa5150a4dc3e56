"""The shipped default model: one recipe, one command (``python -m training train-default --mocap DIR``).

Trained on the mocap folder's BVH files (through :mod:`armnet.mocap`) minus whole held-out performer groups, then
measured on those groups, which it never saw; the measured errors go into the file's metadata and a JSON report.
"""

from __future__ import annotations

import json
import time

import numpy as np
from dataclasses import replace
from pathlib import Path

from armnet import features as feats
from armnet import model as armodel

from training import evaluate, pipeline
from training.data import CleanReport
from training.nets import Ensemble, FirstInputs
from training.train import plot_curves

KIND = "window"
FRAME_MEMBERS = True               # add per-frame (hand6d) members: they generalise better across sources
HELD_OUT = ("bandai2B", "cmu14")   # one Bandai actor (styles masculine, normal) and one CMU subject
AUGMENT: dict = {"sensors": 1}    # one augmented copy per arm: remounted sensors, room error, 30-120 Hz, proportions
SEEDS = (0, 1)                     # two window and two per-frame members, averaged inside one ONNX graph
MAX_EPOCHS = 12                    # bounded: about 3 minutes on two idle cores
MAX_FRAMES = None                  # all training frames (an int caps them, every take keeping its share)
LAGS_S = None                      # None: armnet.features.DEFAULT_LAGS_S
NAME = "armnet-default-window-v2"


def train_recipe(train_arms, seeds=SEEDS, augment=None, max_epochs: int | None = None, progress: bool = True,
                 frame_members: bool = FRAME_MEMBERS, desc: str = "default model", lags_s=LAGS_S):
    """The default model's recipe on ``train_arms``: the ``window`` ensemble (one member per seed) plus, with
    ``frame_members``, as many per-frame members; ``max_epochs`` shortens training (benchmarks).
    Returns (ensemble, kind, histories, summary)."""
    augment = AUGMENT if augment is None else augment
    config = {"max_epochs": max_epochs} if max_epochs else {}
    kind = pipeline.get_kind(KIND, **config)
    if lags_s is not None:
        kind = replace(kind, layout=(kind.layout[0], kind.layout[1], {"lags_s": [float(x) for x in lags_s]}))
    net, hists, summary = pipeline.train_ensemble(kind, train_arms, seeds=seeds, augment=augment,
                                                  progress=progress, desc=desc)
    if frame_members:
        frame_kind = pipeline.get_kind("frame", **config)
        n_frame = feats.input_size(*frame_kind.layout)
        frame_net, frame_hists, frame_summary = pipeline.train_ensemble(frame_kind, train_arms, seeds=seeds,
                                                                        augment=augment, progress=progress,
                                                                        desc=f"{desc} (per-frame)")
        net = Ensemble(list(net.members) + [FirstInputs(m, n_frame) for m in frame_net.members]).eval()
        hists = hists + frame_hists
        summary = dict(summary, shape=net.shape, frame_members=frame_summary,
                       description=f"{kind.description}; averaged with {len(seeds)} per-frame hand6d members")
    return net, kind, hists, summary


def recipe_predictor(seeds=(0,), augment=None, max_epochs: int | None = None, progress: bool = False, **recipe):
    """``train_fn(train_arms, path) -> OnnxPredictor`` for :func:`training.crossval.run_folds`: the recipe,
    exported to ``path`` and loaded back through armnet (the run-time path)."""

    def train_fn(train_arms, path):
        net, kind, _, summary = train_recipe(train_arms, seeds=seeds, augment=augment, max_epochs=max_epochs,
                                             progress=progress, **recipe)
        return armodel.OnnxPredictor(pipeline.export_kind(net, kind, path, Path(path).stem, train_arms, summary))

    return train_fn


def train_default(mocap_dirs, out: Path | None = None, report_dir: Path = Path("out/training/default"),
                  held_out=HELD_OUT, seeds=SEEDS, progress: bool = True) -> dict:
    """Train, export and measure the default model on every BVH under ``mocap_dirs`` (a folder or a list of
    folders) but the ``held_out`` performers; returns the report (also written next to the model)."""
    from training import crossval

    out = Path(out) if out else armodel.default_model_path()
    report_dir = Path(report_dir)
    t0 = time.time()
    clean = CleanReport()
    dirs = [mocap_dirs] if isinstance(mocap_dirs, (str, Path)) else [d for d in mocap_dirs if d]
    every = crossval.load_arms(dirs, report=clean)
    train_arms = [a for a in every if a.labels["performer"] not in held_out]
    test_arms = {g: [a for a in every if a.labels["performer"] == g] for g in held_out}
    if not train_arms:
        raise ValueError(f"{', '.join(map(str, dirs))}: no BVH files to train on")
    train_arms = crossval.cap_frames(train_arms, MAX_FRAMES, np.random.default_rng(0))
    net, kind, hists, summary = train_recipe(train_arms, seeds=seeds, progress=progress, max_epochs=MAX_EPOCHS)
    performers = sorted({a.labels["performer"] for a in train_arms})
    training = dict(summary, kind=KIND, description=summary.get("description", kind.description),
                    performers=performers,
                    files=len({a.labels["file"] for a in train_arms}), frames_per_arm=sum(len(a) for a in train_arms) // 2,
                    arms="right + mirrored left", held_out=list(held_out), cleaning=clean.as_dict(),
                    sources=sorted({a.labels["source"] for a in train_arms}), max_frames=MAX_FRAMES,
                    command="python -m training train-default --mocap <mocap dir> --mocap-extra <mocap-extra dir>")
    # measure on the held-out groups through the exported file (the run-time path)
    tmp = report_dir / "candidate.onnx"
    pipeline.export_kind(net, kind, tmp, NAME, train_arms, training)
    predictor = armodel.OnnxPredictor(tmp)
    errors = {}
    for group, arms in test_arms.items():
        res = evaluate.run(predictor, arms)
        errors[group] = evaluate.summary(res)
        if res:
            evaluate.plot_arm(res[0], report_dir / f"held_out_{group}.png", f"default model on {res[0].arm.labels['take']}"
                              f" ({res[0].arm.labels['side']} arm, never seen)")
    path = pipeline.export_kind(net, kind, out, NAME, train_arms, training, errors)
    for i, hist in enumerate(hists):
        plot_curves(hist, report_dir / f"curves_member{i}.png", f"default model member {i}",
                    "mean loss per pattern (radius-weighted swivel SSE/2)")
    report = {"model": out.name, "name": NAME, "training": training, "errors_held_out": errors,
              "history": [h.as_dict() for h in hists], "seconds_total": round(time.time() - t0, 1)}
    path.with_suffix(".json").write_text(json.dumps(report, indent=1, sort_keys=True))
    tmp.unlink(missing_ok=True)
    return report
