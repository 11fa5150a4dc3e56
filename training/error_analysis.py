"""Where the elbow error comes from: plots of error by elbow flexion, hand height, hand bend and wrist speed, per
source, on performers the model never saw.

``python -m training error-analysis --mocap DIR --mocap-extra DIR [--model FILE] [--out docs/error_analysis]``
writes one PNG per factor, ``by_source.png`` and ``README.md`` (the numbers behind the plots). Frames are the model's
unseen performers (those not in its metadata's ``training.performers``); when the shipped model saw every performer,
its recipe's leave-one-performer-out fold models, each on the group it never saw. The heuristic fallback is drawn
beside it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from training import crossval, evaluate

FACTORS = {
    "elbow_flexion": ("elbow flexion (deg, 0 = straight arm)", np.arange(0, 181, 20)),
    "hand_height": ("hand height above the shoulder (cm)", np.arange(-70, 71, 10)),
    "hand_bend": ("hand bent against the forearm (deg)", np.array([0, 10, 20, 30, 40, 50, 60, 90, 180])),
    "wrist_speed": ("wrist speed (m/s)", np.array([0, 0.25, 0.5, 1, 1.5, 2, 3, 5, 20])),
}


def factors(arm) -> dict[str, np.ndarray]:
    """Per-frame values of each factor for one (right or mirrored left) arm, torso frame."""
    s, e, w = arm.shoulder, arm.elbow, arm.hand_pos
    ua, fa = e - s, w - e
    cos = np.sum(ua * fa, 1) / np.maximum(np.linalg.norm(ua, axis=1) * np.linalg.norm(fa, axis=1), 1e-9)
    forearm = -fa / np.maximum(np.linalg.norm(fa, axis=1, keepdims=True), 1e-9)  # wrist -> elbow
    bend = np.degrees(np.arccos(np.clip(np.sum(arm.hand_rot[:, :, 1] * forearm, 1), -1, 1)))
    v = np.gradient(w, arm.t, axis=0) if len(arm) > 2 else np.zeros_like(w)
    return {"elbow_flexion": np.degrees(np.arccos(np.clip(cos, -1, 1))), "hand_height": 100 * (w[:, 1] - s[1]),
            "hand_bend": bend, "wrist_speed": np.linalg.norm(v, axis=1)}


def table(results: list) -> dict:
    """Concatenated per-frame error (cm), factors and source of a list of ArmResults."""
    err = np.concatenate([100 * r.dist_ik for r in results])
    f = [factors(r.arm) for r in results]
    out = {k: np.concatenate([x[k] for x in f]) for k in FACTORS}
    out["source"] = np.concatenate([np.full(len(r.arm), r.arm.labels["source"]) for r in results])
    out["err"] = err
    return out


def binned(values, err, edges, min_n: int = 30):
    """Bin centres, mean and p95 error and counts per bin (bins with fewer than ``min_n`` frames: NaN)."""
    idx = np.digitize(values, edges) - 1
    rows = []
    for b in range(len(edges) - 1):
        e = err[idx == b]
        ok = len(e) >= min_n
        rows.append((0.5 * (edges[b] + edges[b + 1]), e.mean() if ok else np.nan,
                     np.percentile(e, 95) if ok else np.nan, len(e)))
    return np.array(rows)


def _lopo_results(every, log) -> tuple[list, list]:
    """Held-out ArmResults of the default recipe's LOPO folds (:func:`training.default_model.recipe_predictor`, the
    folds and size ``bench_accuracy`` uses) and of the heuristic on the same frames."""
    import tempfile

    from armnet.model import HeuristicPredictor

    from training import default_model

    with tempfile.TemporaryDirectory() as tmp:
        results = crossval.run_folds(every, crossval.folds(every, ("lopo",)),
                                     default_model.recipe_predictor(max_epochs=default_model.FOLD_EPOCHS),
                                     {"heuristic": HeuristicPredictor()}, max_train_frames=default_model.FOLD_MAX_FRAMES,
                                     out_dir=Path(tmp), log=log)
    return ([r for f in results for r in f.results["model"]], [r for f in results for r in f.results["heuristic"]])


def run(mocap_dirs, out: Path, model=None, log=sys.stderr) -> Path:
    from armnet.model import HeuristicPredictor, load_predictor

    from training.experiment_plots import pyplot, save_figure

    plt = pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pred = load_predictor(model)
    seen = set(pred.meta.get("training", {}).get("performers", []))
    every = crossval.load_arms(mocap_dirs, log=log)
    arms = [a for a in every if a.labels["performer"] not in seen]
    name = pred.meta.get("name", "model")
    if arms:
        res_model, res_heur = evaluate.run(pred, arms), evaluate.run(HeuristicPredictor(), arms)
        what = f"Model `{name}` on performers it never saw"
    elif model is None:   # the shipped model saw everyone: its recipe's leave-one-performer-out fold models
        res_model, res_heur = _lopo_results(every, log)
        arms = [r.arm for r in res_model]
        name = f"{name} recipe, LOPO folds"
        what = (f"The shipped model's recipe (`{pred.meta.get('name', 'model')}`) retrained per leave-one-performer-out"
                " fold at benchmark size, each performer group measured by the fold model that never saw it")
    else:
        raise ValueError(f"{model}: no performers the model has not seen: nothing to analyse")
    tabs = {"model": table(res_model), "heuristic": table(res_heur)}
    sources = sorted(set(tabs["model"]["source"]))
    lines = ["# Elbow error analysis", "",
             f"{what} ({', '.join(sorted({a.labels['performer'] for a in arms}))};"
             f" {len(tabs['model']['err'])} frames, both arms), elbow error with IK in cm. Regenerate with",
             "`python -m training error-analysis --mocap <mocap dir> --mocap-extra <mocap-extra dir> "
             "--out docs/error_analysis`.", ""]
    for key, (label, edges) in FACTORS.items():
        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        lines += [f"## {label}", "", "| bin | " + " | ".join(f"{s} mean (p95), n" for s in sources) + " |",
                  "|---|" + "---|" * len(sources)]
        per = {s: binned(tabs["model"][key][tabs["model"]["source"] == s], tabs["model"]["err"][tabs["model"]["source"] == s],
                         edges) for s in sources}
        for s in sources:
            b = per[s]
            ax.plot(b[:, 0], b[:, 1], "o-", label=f"{name}, {s}")
            ax.plot(b[:, 0], b[:, 2], ":", color=ax.lines[-1].get_color(), label=f"p95, {s}")
            h = tabs["heuristic"]
            hb = binned(h[key][h["source"] == s], h["err"][h["source"] == s], edges)
            ax.plot(hb[:, 0], hb[:, 1], "x--", color=ax.lines[-1].get_color(), alpha=0.5, label=f"heuristic, {s}")
        for i in range(len(edges) - 1):
            cells = []
            for s in sources:
                _, m, p, n = per[s][i]
                cells.append(f"{m:.2f} ({p:.1f}), {int(n)}" if np.isfinite(m) else f"-, {int(n)}")
            lines.append(f"| {edges[i]:g}-{edges[i + 1]:g} | " + " | ".join(cells) + " |")
        lines.append("")
        ax.set_xlabel(label)
        ax.set_ylabel("elbow error with IK (cm)")
        ax.set_title(f"elbow error by {label.split(' (')[0]}")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        save_figure(fig, out / f"{key}.png", dpi=90)
        lines.append(f"![{key}]({key}.png)")
        lines.append("")
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    x = np.arange(len(sources))
    for k, (who, t) in enumerate(tabs.items()):
        means = [t["err"][t["source"] == s].mean() for s in sources]
        ax.bar(x + 0.38 * k, means, 0.38, label=who)
    ax.set_xticks(x + 0.19, sources)
    ax.set_ylabel("mean elbow error with IK (cm)")
    ax.set_title("by capture source (unseen performers)")
    ax.legend()
    save_figure(fig, out / "by_source.png", dpi=90)
    lines += ["## By source", "", "| source | model mean (p95) | heuristic mean |", "|---|---|---|"]
    for s in sources:
        m, h = tabs["model"]["err"][tabs["model"]["source"] == s], tabs["heuristic"]["err"][tabs["heuristic"]["source"] == s]
        lines.append(f"| {s} | {m.mean():.2f} ({np.percentile(m, 95):.1f}) | {h.mean():.2f} |")
    lines += ["", "![by source](by_source.png)", ""]
    (out / "README.md").write_text("\n".join(lines))
    return out
