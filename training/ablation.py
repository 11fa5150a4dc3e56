"""The ablation table of docs/training.md: ``python -m training ablation --mocap DIR --mocap-extra DIR``.

Each variant is the default recipe (``training.default_model.train_recipe``) with one choice changed, trained on the
same folds (``training.crossval``: whole performers or whole sources held out) at the same reduced size (one seed,
``epochs``, ``max_frames`` training patterns: an augmented variant with one copy per arm trains on half as many
real frames plus their copies, so every variant costs the same, unless it says otherwise), and measured on the
held-out arms through its exported ONNX file. A variant's ``sessions`` (a :func:`training.data.session_arms` spec)
turns every take, held-out ones included, into what one recording session gives (re-attached sensors,
self-calibration) before the folds. Writes
``<out>/ablation.json`` and ``<out>/ablation.md`` (the table) and prints the table.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from training import crossval, data

LONG_LAGS_S = (1 / 30, 2 / 30, 4 / 30, 8 / 30, 16 / 30, 1.0)

V3: dict = {"augment": {"sensors": 1}, "balance": None}  # the v3 recipe: sensor augmentation, no source balancing
VARIANTS: dict[str, dict] = {
    "v1 recipe (window + per-frame members, no augmentation)": {"augment": {}},
    "+ sensor augmentation (mounting, room error, 30-120 Hz, drops, proportions)": {"augment": {"sensors": 1}},
    "+ proportions only": {"augment": {"sensors": 1, "sensors_parts": ["proportions"]}},
    "+ sensor augmentation, 1 s causal context": {"augment": {"sensors": 1}, "lags_s": LONG_LAGS_S},
    "+ mounting and room error only": {"augment": {"sensors": 1, "sensors_parts": ["mount", "room"]}},
    "+ sensor augmentation on all the real frames (twice the patterns)": {"augment": {"sensors": 1}, "full_frames": True},
    "+ distance loss (sqrt SSE x radius: the mean elbow error)": {"augment": {"sensors": 1}, "loss": "dist"},
    "+ 3 swivel hypotheses (winner-takes-all, most likely output)": {"augment": {"sensors": 1}, "mixture": 3},
    "+ flexion-weighted loss (SSE x radius^3 / 0.15 m)": {"augment": {"sensors": 1}, "loss": "flex"},
    "+ 12 epochs (the shipped model's)": {"augment": {"sensors": 1}, "epochs": 12},
    "+ causal convolution over the 1 s lags (window members)": {"augment": {"sensors": 1}, "lags_s": LONG_LAGS_S,
                                                                 "arch": "conv", "hidden": (128, 128)},
    "+ GRU over the 1 s lags (window members)": {"augment": {"sensors": 1}, "lags_s": LONG_LAGS_S, "arch": "gru",
                                                  "hidden": (128,)},
    "+ source-balanced training patterns": {"augment": {"sensors": 1}, "balance": "source"},
    "+ causal convolution over the default lags (window members)": {"augment": {"sensors": 1}, "arch": "conv",
                                                                     "hidden": (128, 128)},
    "+ GRU over the default lags (window members)": {"augment": {"sensors": 1}, "arch": "gru", "hidden": (128,)},
    "+ half source-balanced training patterns (source weight ~ sqrt(patterns))": {
        "augment": {"sensors": 1}, "balance": "source", "balance_power": 0.5},
    "+ source-balanced, GRU over the 1 s lags": {"augment": {"sensors": 1}, "balance": "source",
                                                 "lags_s": LONG_LAGS_S, "arch": "gru", "hidden": (128,)},
    "+ source-balanced, causal convolution over the 1 s lags": {"augment": {"sensors": 1}, "balance": "source",
                                                                "lags_s": LONG_LAGS_S, "arch": "conv",
                                                                "hidden": (128, 128)},
    # regularisation (docs/training.md "Regularisation"): each one change against V3
    "v3 recipe (no source balancing: the regularisation rows' reference)": V3,
    "+ weight decay 1e-3 (AdamW; v3 1e-5)": {**V3, "train": {"weight_decay": 1e-3}},
    "+ weight decay 1e-2 (AdamW; v3 1e-5)": {**V3, "train": {"weight_decay": 1e-2}},
    "+ weight decay 0.1 (AdamW; v3 1e-5)": {**V3, "train": {"weight_decay": 0.1}},
    "+ weight decay 1 (AdamW; v3 1e-5)": {**V3, "train": {"weight_decay": 1.0}},
    "+ dropout 0.1 after every hidden layer": {**V3, "train": {"dropout": 0.1}},
    "+ dropout 0.3 after every hidden layer": {**V3, "train": {"dropout": 0.3}},
    "+ smaller members (window 64x64, per-frame 32x32)": {**V3, "hidden": (64, 64), "frame_hidden": (32, 32)},
    "+ one hidden layer (window 256, per-frame 128)": {**V3, "hidden": (256,), "frame_hidden": (128,)},
    "+ input noise 0.05 sd (normalised features, training only)": {**V3, "train": {"input_noise": 0.05}},
    "+ input noise 0.1 sd (normalised features, training only)": {**V3, "train": {"input_noise": 0.1}},
    "+ input noise 0.2 sd (normalised features, training only)": {**V3, "train": {"input_noise": 0.2}},
    "+ input noise 0.3 sd (normalised features, training only)": {**V3, "train": {"input_noise": 0.3}},
    "+ input noise 0.5 sd (normalised features, training only)": {**V3, "train": {"input_noise": 0.5}},
    "+ best epoch on whole held-out training performers (10 % of frames)": {**V3, "val_performers": 0.1},
}
# every row above was measured on the recipe before v4 and v5: no source balancing, no input noise, unless it says so
VARIANTS = {k: {"balance": None, **v, "train": {"input_noise": 0.0, **v.get("train", {})}} for k, v in VARIANTS.items()}
# context inputs (docs/training.md "Context inputs"): each one change against the v5 recipe (the defaults of
# training.default_model: source balancing at power 0.5, input noise 0.1); "augment" is explicit so every row trains
# on half the real frames plus one augmented copy each, as the other rows
V5: dict = {"augment": {"sensors": 1}}
VARIANTS.update({
    "v5 recipe (the context rows' reference)": V5,
    "+ up in the torso frame (world up)": {**V5, "context": ["up"], "up": "world"},
    "+ up in the torso frame (torso up at the take's start)": {**V5, "context": ["up"]},
    "+ other hand (relative to this shoulder / reach)": {**V5, "context": ["other_hand"]},
    "+ up (world) and other hand": {**V5, "context": ["up", "other_hand"], "up": "world"},
    "+ up (start) and other hand": {**V5, "context": ["up", "other_hand"]},
    "+ up (start), 5 deg up tilt per augmented take": {"augment": {"sensors": 1, "up_tilt_deg": 5.0},
                                                      "context": ["up"]},
    "+ up in the torso frame (world up, one upright turn per performer)": {**V5, "context": ["up"],
                                                                           "up": "calibrated"},
    "+ other hand, window members only": {**V5, "context": ["other_hand"], "context_members": "window"},
    "+ other hand, per-frame members only": {**V5, "context": ["other_hand"], "context_members": "frame"},
    "+ up (one upright turn per performer), window members only": {**V5, "context": ["up"], "up": "calibrated",
                                                                     "context_members": "window"},
    "+ up (one upright turn per performer) and other hand, window members only": {
        **V5, "context": ["up", "other_hand"], "up": "calibrated", "context_members": "window"},
    "+ up (start) and other hand, window members only": {**V5, "context": ["up", "other_hand"],
                                                         "context_members": "window"},
    "+ up (one upright turn per take) and other hand, window members only": {
        **V5, "context": ["up", "other_hand"], "up": "calibrated-take", "context_members": "window"},
    "+ other hand, context noise 0.5 sd": {**V5, "context": ["other_hand"], "context_noise": 0.5},
    "+ up (start), context noise 0.5 sd": {**V5, "context": ["up"], "context_noise": 0.5},
    "+ other hand, context noise 1 sd": {**V5, "context": ["other_hand"], "context_noise": 1.0},
    "+ other hand, window members only, context noise 0.5 sd": {**V5, "context": ["other_hand"],
                                                                "context_members": "window", "context_noise": 0.5},
    "+ hand rotation in the arm's swivel frame (6 inputs)": {**V5, "arm_frame": True},
    "+ hand sensor turned by 16 deg sd in augmentation (v5: 8)": {"augment": {"sensors": 1, "hand_rot_sd_deg": 16}},
    "+ arm frame, hand sensor turned by 16 deg sd": {"augment": {"sensors": 1, "hand_rot_sd_deg": 16}, "arm_frame": True},
    "+ arm frame, hand sensor turned by 24 deg sd": {"augment": {"sensors": 1, "hand_rot_sd_deg": 24}, "arm_frame": True},
    "+ hand mounting self-calibrated per take (v5)": {"augment": {"sensors": 1, "calibrate": True},
                                                      "sessions": {"calibrate": True}},
    "+ arm frame, hand mounting self-calibrated per take": {"augment": {"sensors": 1, "calibrate": True},
                                                            "sessions": {"calibrate": True}, "arm_frame": True},
    # the hand sensor's offset in augmentation (v5: remount's 1.5 cm per axis; a wrist pivot leaves 0.33 cm)
    "+ hand offset 0.33 cm sd in augmentation (v5: 1.5; what a wrist pivot leaves)": {
        "augment": {"sensors": 1, "hand_offset_sd_m": 0.0033}},
    "+ hand offset 0 in augmentation": {"augment": {"sensors": 1, "hand_offset_sd_m": 0.0}},
    "+ hand offset 0.75 cm sd in augmentation": {"augment": {"sensors": 1, "hand_offset_sd_m": 0.0075}},
})
FOLDS = ("lopo:bandai2B", "lopo:cmu13_14", "loso:cmu_asf", "loso:cmu_daz")


def select(patterns) -> dict[str, dict]:
    """The variants whose name contains any of ``patterns`` (case-insensitive), in table order; all when empty."""
    if not patterns:
        return VARIANTS
    chosen = {k: v for k, v in VARIANTS.items() if any(p.lower() in k.lower() for p in patterns)}
    if not chosen:
        raise ValueError(f"no variant matches {', '.join(patterns)} (known: {'; '.join(VARIANTS)})")
    return chosen


def run(mocap_dirs, out: Path, variants=None, fold_names=FOLDS, epochs: int = 6, max_frames: int = 20000,
        seeds=(0,), log=sys.stderr) -> dict:
    """Train and measure ``variants`` (default all) on the folds named ``fold_names`` (``protocol:name``; None:
    every fold of :func:`training.crossval.folds`), members seeded with ``seeds`` (initialisation and validation
    split; the capped training frames stay the same); returns the report (also ``<out>/ablation.json``)."""
    from training.default_model import recipe_predictor

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    arms = crossval.load_arms(mocap_dirs, log=log)
    fold_list = [f for f in crossval.folds(arms) if fold_names is None or f"{f.protocol}:{f.name}" in fold_names]
    report = {"folds": [f"{f.protocol}:{f.name}" for f in fold_list], "epochs": epochs, "max_frames": max_frames,
              "seeds": list(seeds), "variants": {}}
    path = out / "ablation.json"
    if path.exists():  # resume: keep variants already measured with the same settings
        old = json.loads(path.read_text())
        keys = ("folds", "epochs", "max_frames", "seeds")
        if {k: old.get(k, [0] if k == "seeds" else None) for k in keys} == {k: report[k] for k in keys}:
            report["variants"] = old.get("variants", {})
    for name, recipe in (variants or VARIANTS).items():
        if name in report["variants"]:
            continue
        t0 = time.time()
        print(f"variant: {name}", file=log)
        recipe = dict(recipe)
        copies = 0 if recipe.pop("full_frames", False) else int(recipe.get("augment", {}).get("sensors", 0))
        n_epochs = int(recipe.pop("epochs", epochs))
        sessions = recipe.pop("sessions", None)  # training.data.session_arms: remounted / self-calibrated takes
        fold_arms = data.session_arms(arms, sessions, np.random.default_rng(0)) if sessions else arms
        fold_arms = data.with_up_all(fold_arms, recipe.pop("up", "start"))  # held-out arms included
        results = crossval.run_folds(fold_arms, fold_list, recipe_predictor(seeds=seeds, max_epochs=n_epochs, **recipe),
                                     max_train_frames=max_frames // (1 + copies), out_dir=out / "models", log=log)
        report["variants"][name] = {"recipe": {k: (list(v) if isinstance(v, tuple) else v)
                                               for k, v in (variants or VARIANTS)[name].items()},
                                    "summary": crossval.summarise(results), "seconds": round(time.time() - t0)}
        path.write_text(json.dumps(report, indent=1))
    table = markdown(report)
    (out / "ablation.md").write_text(table)
    print(table)
    return report


def markdown(report: dict) -> str:
    """The table: one row per variant, mean (p95) elbow error in cm with IK per fold and per protocol."""
    folds = report["folds"]
    head = "| variant | " + " | ".join(f.replace(":", " ") for f in folds) + " | LOPO mean (p95) | LOSO mean |"
    lines = [head, "|" + "---|" * (len(folds) + 3)]
    for name, v in report["variants"].items():
        s = v["summary"]
        cells = []
        for f in folds:
            protocol, fold = f.split(":")
            x = s.get(protocol, {}).get("per_fold", {}).get(fold)
            cells.append(f"{x['mean_cm']:.2f} ({x['p95_cm']:.1f})" if x else "-")
        lopo, loso = s.get("lopo", {}).get("overall"), s.get("loso", {}).get("overall")
        cells.append(f"{lopo['mean_cm']:.2f} ({lopo['p95_cm']:.1f})" if lopo else "-")
        cells.append(f"{loso['mean_cm']:.2f}" if loso else "-")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def warm_call_ms(path: Path, calls: int = 500, warmup: int = 50) -> float:
    """The median ``time.thread_time`` of one warm onnxruntime call of the model file at ``path`` on a (2, inputs)
    float32 batch (both arms), ms, through armnet's session."""
    from armnet import model as armodel

    session = armodel.OnnxPredictor(path).session
    x = np.random.default_rng(0).normal(size=(2, session.get_inputs()[0].shape[1])).astype(np.float32)
    feed = {session.get_inputs()[0].name: x}
    for _ in range(warmup):
        session.run(None, feed)
    times = []
    for _ in range(calls):
        c0 = time.thread_time()
        session.run(None, feed)
        times.append(time.thread_time() - c0)
    return float(np.median(times)) * 1e3


def over_seeds(reports: list[dict]) -> str:
    """One table of several runs of :func:`run` that differ only in their seeds (each a report, as
    ``ablation.json``): per variant measured in every run, the LOPO and LOSO mean (p95) cm of each run and their
    mean over the runs, then the per-source and per-fold means averaged over the runs."""
    names = [n for n in reports[0]["variants"] if all(n in r["variants"] for r in reports)]
    seeds = ["+".join(str(s) for s in r.get("seeds", [0])) for r in reports]
    head = ("| variant | " + " | ".join(f"{p} seed {s}" for p in ("LOPO", "LOSO") for s in seeds)
            + " | LOPO mean over seeds (p95) | LOSO mean over seeds (p95) |")
    lines = [head, "|" + "---|" * (2 * len(seeds) + 3)]
    detail_keys: list[tuple[str, str, str]] = []
    for name in names:
        sums = [r["variants"][name]["summary"] for r in reports]
        cells = [f"{s[p]['overall']['mean_cm']:.2f} ({s[p]['overall']['p95_cm']:.1f})" for p in ("lopo", "loso")
                 for s in sums]
        for p in ("lopo", "loso"):
            mean = np.mean([s[p]["overall"]["mean_cm"] for s in sums])
            p95 = np.mean([s[p]["overall"]["p95_cm"] for s in sums])
            cells.append(f"{mean:.3f} ({p95:.2f})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        for p in ("lopo", "loso"):
            for what in ("per_source", "per_fold"):
                for k in sums[0][p][what]:
                    if (p, what, k) not in detail_keys and not (p == "loso" and what == "per_fold"):
                        detail_keys.append((p, what, k))
    head2 = "| variant | " + " | ".join(f"{p} {k}" for p, _, k in detail_keys) + " |"
    lines += ["", "Mean (p95) cm over the seeds, per source and per fold (a LOSO fold is its source):", "",
              head2, "|" + "---|" * (len(detail_keys) + 1)]
    for name in names:
        sums = [r["variants"][name]["summary"] for r in reports]
        cells = []
        for p, what, k in detail_keys:
            vals = [s[p][what].get(k) for s in sums]
            cells.append("-" if any(v is None for v in vals) else
                         f"{np.mean([v['mean_cm'] for v in vals]):.2f} ({np.mean([v['p95_cm'] for v in vals]):.1f})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def live_costs(names=None, calls: int = 500, out: Path = Path("out/ablation/live_cost")) -> dict[str, float]:
    """The live cost of each variant's network (default: those with an ``arch``) at the shipped model's size (two
    window and two per-frame members in one graph; untrained: the cost does not depend on the weights) beside the
    shipped file: the median ``time.thread_time`` of one warm onnxruntime call on a (2, inputs) float32 batch,
    ms, through armnet's session. Prints and returns ``live_call_ms_<name>=value``."""
    from dataclasses import replace

    from armnet import armspec
    from armnet import features as feats
    from armnet import model as armodel
    from training import pipeline
    from training.default_model import SEEDS
    from training.nets import Ensemble, FirstInputs

    out = Path(out)
    chosen = {k: v for k, v in VARIANTS.items() if (k in names if names else "arch" in v and "balance" not in v)}
    chosen = {"v3 recipe": {}, **chosen}
    costs = {"shipped": warm_call_ms(armodel.default_model_path(), calls)}
    for name, recipe in chosen.items():
        kind = pipeline.get_kind("window", tuple(recipe["hidden"]) if recipe.get("hidden") else None,
                                 arch=recipe.get("arch", "mlp"))
        if recipe.get("lags_s"):
            kind = replace(kind, layout=("hand6d-window", 1, {"lags_s": list(recipe["lags_s"])}))
        frame = pipeline.make_net(pipeline.get_kind("frame"))
        net = Ensemble([pipeline.make_net(kind) for _ in SEEDS] + [FirstInputs(frame, 10) for _ in SEEDS]).eval()
        lags = recipe.get("lags_s")
        key = f"{kind.arch}_{f'{max(lags):g}s' if lags else 'default'}_lags"
        path = pipeline.export_kind(net, kind, out / f"{key}.onnx", key)
        costs[key] = warm_call_ms(path, calls)
        print(f"{key}: {net.shape}, {feats.input_size(*kind.layout)} inputs, {armspec.get_spec(*kind.spec).name}")
    for key, ms in costs.items():
        print(f"live_call_ms_{key}={ms:.4f}")
    return costs
