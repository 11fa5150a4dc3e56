"""Variance reduction on the benchmark folds: ensemble size, bagged members, causal output smoothing.

``python -m training.variance_study train --out DIR [--members seed0 seed1 ... bagperf0 ... bagtake0 ...]``
trains, per fold of :func:`training.crossval.folds` (every LOPO and LOSO fold) at the recipe's benchmark size
(:data:`training.default_model.FOLD_EPOCHS`, ``FOLD_MAX_FRAMES`` real training frames + the recipe's augmented copy),
ONE member of each kind (a ``hand6d-window`` and a per-frame ``hand6d`` network, exactly as
:func:`training.default_model.train_recipe` builds them) per member tag, and keeps it (``<out>/members/<fold>/<tag>.pt``):

- ``seed<k>``: the recipe's member with seed ``k`` (initialisation, validation split, augmentation, balancing draw)
  on the fold's capped training frames: an ensemble of ``seed0 .. seed<n-1>`` is the recipe with ``seeds=(0..n-1)``
  (``train_ensemble`` trains each seed independently; :class:`training.nets.Ensemble` averages the outputs).
- ``bagperf<k>``: seed ``k``, trained on the fold's training arms without a random quarter of its performer groups
  (at least one), capped to the same number of frames afterwards (so it costs the same).
- ``bagtake<k>``: seed ``k``, on a random 70 % of the fold's training files (both arms of a file together), capped
  to the same number of frames afterwards.

``python -m training.variance_study evaluate --out DIR --ensemble NAME=tag,tag,... [--smoothing SPEC ...]``
builds each named ensemble per fold as ONE graph (window members first, then the per-frame ones, as the recipe),
exports it through :func:`training.pipeline.export_kind`, loads it through armnet and measures it on the held-out
arms (:func:`training.evaluate.run`: IK, every held-out frame once); each ``--smoothing`` (``none``,
``ema:<tau_s>``, ``euro:<min_cutoff_hz>:<beta>[:<d_cutoff_hz>]``) is the run-time predictor's output filter
(:mod:`armnet.smoothing`) set on the loaded model. Writes ``<out>/evaluate.json`` (resumable) and prints
``name smoothing protocol mean p95 per-source`` lines. ``table`` prints ``evaluate.json`` as markdown; ``jitter
--ensemble NAME`` how much of an evaluated ensemble's swivel error is fast enough for a smoother to remove;
``live-cost`` the warm onnxruntime call of the recipe's graph with 1, 2, 4, 8 members of each kind.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from training import crossval, data, evaluate, pipeline
from training import default_model as dm
from training.nets import Ensemble, FirstInputs


def kinds(epochs: int = dm.FOLD_EPOCHS, **overrides):
    """(window kind, per-frame kind) of the recipe at ``epochs`` (``overrides``: TrainConfig fields changed)."""
    config = dict(dict(max_epochs=epochs, loss=dm.LOSS, **dm.TRAIN), **overrides)
    return (pipeline.get_kind(dm.KIND, None, mixture=dm.MIXTURE, arch=dm.ARCH, **config),
            pipeline.get_kind("frame", None, mixture=dm.MIXTURE, **config))


def tag_config(tag: str) -> tuple[str, dict]:
    """(data tag, TrainConfig overrides) of a member tag ``<data tag>[@field=value,...]``, e.g. ``seed1@input_noise=0.3``:
    the recipe's member with those training fields changed (diverse members)."""
    base, _, extra = tag.partition("@")
    return base, {k: float(v) for k, v in (kv.split("=") for kv in extra.split(",") if kv)}


def member_arms(tag: str, train_full: list, max_frames: int) -> tuple[int, list]:
    """(seed, training arms) of a member tag on a fold's (uncapped) training arms."""
    tag = tag_config(tag)[0]
    for prefix in ("bagperf", "bagtake", "seed"):
        if tag.startswith(prefix):
            k = int(tag[len(prefix):])
            break
    else:
        raise ValueError(f"unknown member tag {tag!r}")
    arms = train_full
    rng = np.random.default_rng(1000 + k)
    if prefix == "bagperf":
        groups = sorted({a.labels["performer"] for a in arms})
        drop = set(rng.choice(groups, size=max(1, round(len(groups) / 4)), replace=False).tolist())
        arms = [a for a in arms if a.labels["performer"] not in drop]
    elif prefix == "bagtake":
        files = sorted({a.labels["file"] for a in arms})
        keep = set(rng.choice(files, size=max(1, round(0.7 * len(files))), replace=False).tolist())
        arms = [a for a in arms if a.labels["file"] in keep]
    # the plain members share the fold's capped frames (crossval.run_folds: rng 0); bagged ones their own stretch
    arms = crossval.cap_frames(arms, max_frames, np.random.default_rng(0 if prefix == "seed" else 2000 + k))
    return k, [replace(a, labels=dict(a.labels)) for a in arms]


def train(mocap_dirs, out: Path, tags, epochs: int = dm.FOLD_EPOCHS, max_frames: int = dm.FOLD_MAX_FRAMES,
          fold_names=None, log=sys.stderr) -> None:
    torch.set_num_threads(1)
    arms = crossval.load_arms(mocap_dirs, log=log)
    fold_list = [f for f in crossval.folds(arms) if not fold_names or f"{f.protocol}:{f.name}" in fold_names]
    for tag in tags:
        wkind, fkind = kinds(epochs, **tag_config(tag)[1])
        for fold in fold_list:
            path = Path(out) / "members" / f"{fold.protocol}_{fold.name}" / f"{tag}.pt"
            if path.exists():
                continue
            t0 = time.time()
            train_full, _ = fold.split(arms)
            seed, tarms = member_arms(tag, train_full, max_frames)
            kw = dict(seed=seed, augment=dm.AUGMENT, progress=False, balance=dm.BALANCE,
                      balance_power=dm.BALANCE_POWER)
            wnet, _, wsum = pipeline.train_kind(wkind, tarms, desc=f"{fold.name} {tag}", **kw)
            fnet, _, fsum = pipeline.train_kind(fkind, tarms, desc=f"{fold.name} {tag} (per-frame)", **kw)
            path.parent.mkdir(parents=True, exist_ok=True)
            torch.save({"window": wnet.eval(), "frame": fnet.eval(), "frames": data.n_frames(tarms),
                        "performers": sorted({a.labels["performer"] for a in tarms}),
                        "summaries": [wsum, fsum]}, path)
            print(f"{fold.protocol}:{fold.name} {tag}: {data.n_frames(tarms)} frames, "
                  f"{time.time() - t0:.0f} s", file=log, flush=True)


def ensemble_net(members: list[dict]):
    wkind, fkind = kinds()
    import armnet.features as feats

    n_frame = feats.input_size(*fkind.layout)
    return Ensemble([m["window"] for m in members] + [FirstInputs(m["frame"], n_frame) for m in members]).eval()


def live_costs(sizes=(1, 2, 4, 8), calls: int = 2000, out: Path = Path("out/variance/live_cost")) -> dict:
    """The warm live cost of the recipe's graph with ``n`` window + ``n`` per-frame members for each ``n`` of
    ``sizes`` (untrained: the cost does not depend on the weights), beside the shipped file: the median
    ``time.thread_time`` of one onnxruntime call on a (2, inputs) float32 batch (both arms), ms, through armnet's
    session. Prints and returns ``live_call_ms_<name>=value``."""
    from armnet import model as armodel
    from training.ablation import warm_call_ms

    def call_ms(path: Path) -> float:
        return warm_call_ms(path, calls, warmup=100)

    torch.set_num_threads(1)
    wkind, fkind = kinds()
    costs = {"shipped": call_ms(armodel.default_model_path())}
    for n in sizes:
        members = [{"window": pipeline.make_net(wkind), "frame": pipeline.make_net(fkind)} for _ in range(n)]
        path = pipeline.export_kind(ensemble_net(members), wkind, Path(out) / f"members_{n}.onnx", f"members-{n}")
        costs[f"{n}+{n}_members"] = call_ms(path)
    for key, ms in costs.items():
        print(f"live_call_ms_{key}={ms:.4f}")
    return costs


def parse_smoothing(spec: str):
    """``none`` -> None; ``ema:<tau>``; ``euro:<min_cutoff>:<beta>[:<d_cutoff>]`` -> the metadata dict."""
    if spec == "none":
        return None
    parts = spec.split(":")
    if parts[0] == "ema":
        return {"kind": "ema", "tau_s": float(parts[1])}
    if parts[0] == "euro":
        d = {"kind": "one_euro", "min_cutoff_hz": float(parts[1]), "beta": float(parts[2])}
        if len(parts) > 3:
            d["d_cutoff_hz"] = float(parts[3])
        return d
    raise ValueError(f"unknown smoothing {spec!r}")


def evaluate_all(mocap_dirs, out: Path, ensembles: dict[str, list[str]], smoothings, log=sys.stderr) -> dict:
    from armnet import model as armodel

    torch.set_num_threads(1)
    out = Path(out)
    report_path = out / "evaluate.json"
    report = json.loads(report_path.read_text()) if report_path.exists() else {}
    arms = crossval.load_arms(mocap_dirs, log=log)
    fold_list = crossval.folds(arms)
    wkind, _ = kinds()
    for name, tags in ensembles.items():
        todo = [s for s in smoothings if f"{name}|{s}" not in report]
        if not todo:
            continue
        results: dict[str, list] = {s: [] for s in todo}
        for fold in fold_list:
            key = f"{fold.protocol}_{fold.name}"
            members = [torch.load(out / "members" / key / f"{t}.pt", weights_only=False) for t in tags]
            train_full, test = fold.split(arms)
            path = out / "ensembles" / name / f"{key}.onnx"
            pipeline.export_kind(ensemble_net(members), wkind, path, f"{name}-{key}", train_full[:4],
                                 {"members": tags})
            pred = armodel.OnnxPredictor(path)
            for s in todo:
                pred.smoothing = parse_smoothing(s)
                results[s].append(crossval.FoldResult(fold, {"model": evaluate.run(pred, test)}))
        for s in todo:
            summ = crossval.summarise(results[s])
            report[f"{name}|{s}"] = {"members": tags, "smoothing": s, "summary": summ}
            print_line(name, s, summ)
        report_path.write_text(json.dumps(report, indent=1))
    return report


def print_line(name: str, s: str, summ: dict, file=sys.stdout) -> None:
    cells = []
    for p in ("lopo", "loso"):
        o = summ[p]["overall"]
        src = " ".join(f"{k}={v['mean_cm']:.2f}" for k, v in summ[p]["per_source"].items())
        cells.append(f"{p} {o['mean_cm']:.3f} (p95 {o['p95_cm']:.2f}) [{src}]")
    print(f"{name} | {s} | " + " | ".join(cells), file=file, flush=True)


def jitter(mocap_dirs, out: Path, name: str, log=sys.stderr) -> dict:
    """How much of an evaluated ensemble's swivel error (``<out>/ensembles/<name>``) a smoother could remove, per
    protocol: the RMS swivel-angle error, the part above a CENTRED (non-causal) 0.1 s moving average, and the RMS
    swivel speed predicted and true (deg, deg/s; network outputs unfiltered, every held-out frame once)."""
    from armnet import armspec
    from armnet import model as armodel

    arms = crossval.load_arms(mocap_dirs, log=log)
    spec = armspec.get_spec("swivel", 1)
    acc: dict = {}
    for fold in crossval.folds(arms):
        pred = armodel.OnnxPredictor(Path(out) / "ensembles" / name / f"{fold.protocol}_{fold.name}.onnx")
        a_sum = acc.setdefault(fold.protocol, np.zeros(5))
        for a in fold.split(arms)[1]:
            pred.reset()
            y = pred.run(pred.inputs(a.hand_pos, a.hand_rot, a.measurements, t=a.t)).astype(float)
            yt = spec.encode(a.elbow, a.hand_pos, a.measurements)
            ap, at = np.arctan2(y[:, 1], y[:, 0]), np.arctan2(yt[:, 1], yt[:, 0])
            e = np.angle(np.exp(1j * (ap - at)))
            k = max(1, int(round(0.1 / float(np.median(np.diff(a.t))))))
            hi = e - np.convolve(e, np.ones(k) / k, mode="same")
            dt = np.diff(a.t)
            a_sum += [(e ** 2).sum(), (hi ** 2).sum(), ((np.diff(np.unwrap(ap)) / dt) ** 2).sum(),
                      ((np.diff(np.unwrap(at)) / dt) ** 2).sum(), len(e)]
    res = {}
    for p, (e2, h2, dp2, dt2, n) in acc.items():
        res[p] = {"rms_err_deg": float(np.degrees(np.sqrt(e2 / n))), "rms_above_centred_0.1s_deg":
                  float(np.degrees(np.sqrt(h2 / n))), "share_of_variance": float(h2 / e2),
                  "rms_speed_pred_deg_s": float(np.degrees(np.sqrt(dp2 / n))),
                  "rms_speed_true_deg_s": float(np.degrees(np.sqrt(dt2 / n)))}
        print(f"{p}: " + ", ".join(f"{k}={v:.3f}" for k, v in res[p].items()))
    return res


def markdown(report: dict, keys=None) -> str:
    """The table of ``evaluate.json`` entries (``name|smoothing``; default all): members, smoothing, LOPO mean (p95)
    and per source, LOSO mean (p95) and per held-out source, cm with IK."""
    keys = keys or list(report)
    first = report[keys[0]]["summary"]
    lopo_src, loso_src = list(first["lopo"]["per_source"]), list(first["loso"]["per_source"])
    head = (["ensemble", "members", "smoothing", "LOPO mean (p95)"] + [f"LOPO {s}" for s in lopo_src]
            + ["LOSO mean (p95)"] + [f"LOSO {s}" for s in loso_src])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in keys:
        v = report[key]
        s = v["summary"]
        cells = [key.split("|")[0], ", ".join(v["members"]), v["smoothing"]]
        for p, srcs in (("lopo", lopo_src), ("loso", loso_src)):
            o = s[p]["overall"]
            cells.append(f"{o['mean_cm']:.3f} ({o['p95_cm']:.2f})")
            cells += [f"{s[p]['per_source'][x]['mean_cm']:.2f}" for x in srcs]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    import os

    p = argparse.ArgumentParser(prog="python -m training.variance_study", description=__doc__)
    p.add_argument("command", choices=["train", "evaluate", "live-cost", "table", "jitter"])
    p.add_argument("--mocap", default=os.environ.get("ARMNET_MOCAP_DIR"))
    p.add_argument("--mocap-extra", default=os.environ.get("ARMNET_MOCAP_EXTRA_DIR"))
    p.add_argument("--out", default="out/variance")
    p.add_argument("--members", nargs="*", default=["seed0", "seed1", "seed2", "seed3"])
    p.add_argument("--folds", nargs="*")
    p.add_argument("--ensemble", action="append", default=[], metavar="NAME=tag,tag")
    p.add_argument("--smoothing", nargs="*", default=["none"])
    a = p.parse_args(argv)
    dirs = [a.mocap, a.mocap_extra]
    if a.command == "live-cost":
        live_costs()
    elif a.command == "jitter":
        for e in a.ensemble:
            jitter(dirs, Path(a.out), e.partition("=")[0])
    elif a.command == "table":
        print(markdown(json.loads((Path(a.out) / "evaluate.json").read_text())))
    elif a.command == "train":
        train(dirs, Path(a.out), a.members, fold_names=a.folds)
    else:
        ens = {e.partition("=")[0]: e.partition("=")[2].split(",") for e in a.ensemble}
        evaluate_all(dirs, Path(a.out), ens, a.smoothing)
    return 0


if __name__ == "__main__":
    sys.exit(main())
