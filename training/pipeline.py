"""The one path from motion to an exported model: load arms, build patterns, train a model kind, export it.

Model kinds (``KINDS``):

- ``thesis``: the thesis network, 6xHxHx2 sigmoid MLP on the thesis inputs and ``thesis-pitch-yaw`` outputs,
  backpropagation with momentum (appendix B), early stopping on validation error.
- ``frame``: per-frame MLP, 6-D hand rotation (``hand6d``), ``swivel`` (cos, sin) output.
- ``window``: the same with causal temporal context (``hand6d-window``: hand velocities over the last 0.27 s).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from armnet import armspec
from armnet import features as feats

from training import data
from training.data import Arm, CleanReport
from training.export import export, metadata
from training.nets import ARCHS, ArmMLP, SwivelMixture, ThesisMLP
from training.train import History, TrainConfig, fit, set_seed


@dataclass
class Kind:
    spec: tuple[str, int]
    layout: tuple[str, int, dict]
    hidden: tuple[int, ...]
    config: TrainConfig
    description: str
    normalisation: str = ""
    mixture: int = 0  # > 0: that many swivel hypotheses (training.nets.SwivelMixture)
    arch: str = "mlp"  # training.nets.ARCHS: "mlp", or over a hand6d-window row's lags "conv" / "gru"


KINDS: dict[str, Kind] = {
    "thesis": Kind(("thesis-pitch-yaw", 1), ("thesis-6", 1, {}), (8, 8),
                   TrainConfig(optimizer="backprop", lr=0.05, momentum=0.9, batch_size=16, max_epochs=60, patience=10),
                   "thesis 6x8x8x2 sigmoid MLP, backprop with momentum (appendix B)",
                   "thesis 2.5.1: hand position / (l_s+l_ua+l_la) / 2 + 0.5, hand Euler angles / 360; outputs "
                   "pitch, yaw / 360 (armnet.armspec thesis-pitch-yaw v1)"),
    "frame": Kind(("swivel", 1), ("hand6d", 1, {}), (128, 128),
                  TrainConfig(optimizer="adamw", lr=3e-3, batch_size=256, max_epochs=40, patience=8),
                  "per-frame MLP, 6-D hand rotation, swivel (cos, sin) output",
                  "inputs standardised inside the graph (training mean/std); outputs swivel cos, sin"),
    "window": Kind(("swivel", 1), ("hand6d-window", 1, {"lags_s": list(feats.DEFAULT_LAGS_S)}), (256, 256),
                   TrainConfig(optimizer="adamw", lr=3e-3, batch_size=256, max_epochs=40, patience=8),
                   "temporal MLP: 6-D hand pose plus hand velocities over the last 0.27 s, swivel (cos, sin)",
                   "inputs standardised inside the graph (training mean/std); outputs swivel cos, sin"),
}


ARCH_DESCRIPTIONS = {"conv": "causal 1-D convolution over the lags", "gru": "GRU over the lags, oldest first"}


def get_kind(name: str, hidden: tuple[int, ...] | None = None, mixture: int = 0, arch: str = "mlp",
             **config) -> Kind:
    if name not in KINDS:
        raise ValueError(f"unknown model kind {name!r} (known: {', '.join(KINDS)})")
    k = KINDS[name]
    if arch != "mlp":
        if arch not in ARCH_DESCRIPTIONS or k.layout[0] != "hand6d-window" or mixture:
            raise ValueError(f"arch {arch!r} needs a hand6d-window kind and no mixture (known: mlp, "
                             f"{', '.join(ARCH_DESCRIPTIONS)})")
        k = replace(k, arch=arch, description=k.description.replace("temporal MLP", ARCH_DESCRIPTIONS[arch]))
    if hidden is not None:
        k = replace(k, hidden=tuple(hidden))
    if mixture:
        k = replace(k, mixture=int(mixture), description=f"{k.description}; {mixture} swivel hypotheses, the most "
                                                           f"likely one output")
    if config:
        k = replace(k, config=replace(k.config, **config))
    return k


# --------------------------------------------------------------------------------------------------- loading
def load_mocap_arms(root, performers=None, exclude=(), report: CleanReport | None = None) -> list[Arm]:
    """Arms (right + mirrored left) of every BVH under ``root`` whose performer group is in ``performers`` (all
    when None) and not in ``exclude``, cleaned (counts added to ``report``)."""
    from armnet.mocap import load_bvh_body_motion, mocap_files

    arms = []
    for f in mocap_files(root):
        lab = f.labels.to_dict()
        if (performers is not None and lab["performer"] not in performers) or lab["performer"] in exclude:
            continue
        motion = load_bvh_body_motion(f.path)
        arms += data.cleaned(data.arms_from_motion(motion, dict(lab, take=f.labels.take_name, file=f.path.name)), report)
    return arms


# -------------------------------------------------------------------------------------------------- training
def make_net(kind: Kind) -> torch.nn.Module:
    spec = armspec.get_spec(*kind.spec)
    n_in = feats.input_size(*kind.layout)
    if kind.spec[0].startswith("thesis"):
        return ThesisMLP(n_in, kind.hidden, spec.n_outputs)
    if kind.mixture:
        return SwivelMixture(n_in, kind.hidden, kind.mixture)
    return ARCHS[kind.arch](n_in, kind.hidden, spec.n_outputs,
                            **({"dropout": kind.config.dropout} if kind.config.dropout else {}))


def train_kind(kind: Kind, train_arms: list[Arm], val_arms: list[Arm] | None = None, seed: int = 0,
               val_share: float = 0.1, augment: dict | None = None, desc: str = "train",
               progress: bool = True, on_epoch=None, balance: str | None = None,
               balance_power: float = 1.0) -> tuple[torch.nn.Module, History, dict]:
    """Train one model of ``kind``: 90/10 split of ``train_arms`` into training/validation by one-second blocks
    (or ``val_arms`` as validation), optional augmentation of the training part, randomised order.

    ``augment``: ``{"proportions": copies, "noise": copies, "sensors": copies, "sensors_parts": [...]}``
    (:func:`training.data.augment`). ``balance`` (an arm label, e.g. ``"source"``): the training patterns are
    redrawn (as many, with replacement) so that every value of that label weighs equally (``balance_power`` < 1:
    partly, see :func:`balanced`). Returns (net, history, summary)."""
    rng = np.random.default_rng(seed)
    spec = armspec.get_spec(*kind.spec)
    arms = [replace(a, labels=dict(a.labels, origin=i)) for i, a in enumerate(train_arms)]
    aug = dict(augment or {})
    extra = data.augment(arms, aug, rng)
    p_main = data.patterns(arms, kind.layout, spec)
    if val_arms is None:
        train_p, val_p = data.split_train_val(p_main, val_share, rng)
        # augmented copies inherit the split of the arm they came from (blocks are numbered the same way)
        if extra:
            p_extra = data.patterns(extra, kind.layout, spec)
            train_p = data.Patterns.concat([train_p, p_extra.take(~np.isin(p_extra.block, val_p.block))])
    else:
        train_p = data.Patterns.concat([p_main] + ([data.patterns(extra, kind.layout, spec)] if extra else []))
        val_p = data.patterns(val_arms, kind.layout, spec)
    if balance:
        train_p = balanced(train_p, [a.labels[balance] for a in arms], rng, balance_power)
    train_p = data.shuffled(train_p, rng)
    set_seed(seed)  # the initial weights too
    net = make_net(kind)
    cfg = replace(kind.config, seed=seed, progress=progress)
    hist = fit(net, train_p, val_p, cfg, weighted=spec.name == "swivel", desc=desc, on_epoch=on_epoch)
    summary = {"train_patterns": len(train_p), "val_patterns": len(val_p), "augment": aug, "seed": seed,
               "shape": net.shape, "best_epoch": hist.best_epoch, "epochs": len(hist.val),
               "best_val_loss": hist.best_val, "seconds": round(hist.seconds, 1), "optimizer": cfg.optimizer,
               "lr": cfg.lr, "momentum": cfg.momentum, "batch_size": cfg.batch_size, "loss": cfg.loss,
               "weight_decay": cfg.weight_decay, "dropout": cfg.dropout, "input_noise": cfg.input_noise,
               "mixture": kind.mixture, "arch": kind.arch, "balance": balance, "balance_power": balance_power}
    return net, hist, summary


def balanced(p: data.Patterns, groups: list, rng: np.random.Generator, power: float = 1.0) -> data.Patterns:
    """``len(p)`` patterns drawn with replacement, a pattern's chance proportional to ``1 / n ** power`` for the
    ``n`` patterns of its group, so a group weighs as ``n ** (1 - power)``: ``power`` 1, every group equally; 0,
    as without balancing. ``groups[i]`` is the group of the arm numbered ``i`` (a pattern's block is
    ``arm number * 1_000_000 + second``, see :func:`training.data.patterns`)."""
    g = np.asarray(groups)[p.block // 1_000_000]
    _, idx, counts = np.unique(g, return_inverse=True, return_counts=True)
    prob = counts[idx] ** -float(power)
    return p.take(rng.choice(len(p), size=len(p), p=prob / prob.sum()))


def train_ensemble(kind: Kind, train_arms: list[Arm], seeds=(0, 1, 2), desc: str = "train", **kw) -> tuple[torch.nn.Module, list, dict]:
    """``len(seeds)`` networks of ``kind`` (each with its own seeded split and initialisation) averaged into one
    :class:`training.nets.Ensemble`; returns (ensemble, histories, summary of the first with all seeds)."""
    from training.nets import Ensemble

    nets, hists, summaries = [], [], []
    for seed in seeds:
        net, hist, summary = train_kind(kind, train_arms, seed=seed, desc=f"{desc} seed {seed}", **kw)
        nets.append(net)
        hists.append(hist)
        summaries.append(summary)
    summary = dict(summaries[0], seeds=list(seeds), members=len(nets), shape=Ensemble(nets).shape,
                   best_val_loss=[s["best_val_loss"] for s in summaries], epochs=[s["epochs"] for s in summaries],
                   best_epoch=[s["best_epoch"] for s in summaries], seconds=sum(s["seconds"] for s in summaries))
    return Ensemble(nets).eval(), hists, summary


def export_kind(net: torch.nn.Module, kind: Kind, path, name: str, check_arms: list[Arm] | None = None,
                training: dict | None = None, errors: dict | None = None, frame_rate_hz: float = 30.0) -> Path:
    """Export with metadata; checked against PyTorch on real inputs from ``check_arms`` when given."""
    spec = armspec.get_spec(*kind.spec)
    meta = metadata(kind.layout, spec, name, kind.normalisation, frame_rate_hz, training, errors)
    x = None
    if check_arms:
        x = data.patterns(check_arms[:4], kind.layout, spec).x[:2000]
    return export(net, meta, path, x)
