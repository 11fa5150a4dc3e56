"""Personalise a model on one user's takes: fine-tune an exported model (by default the shipped one) and export it.

The thesis's best networks were user-specific (6.2, 7.2: 1.4–1.8 cm); here the user-specific network starts from
the general one instead of from random weights, so a few minutes of the user's own takes are enough:

1. the model file is read back into PyTorch (:func:`load_torch`: the graph's initializers are the network's
   ``state_dict``; the rebuilt network is checked against onnxruntime on random inputs). An ensemble is
   fine-tuned as one network: every member's weights move, on the loss of the averaged output, which is what runs;
2. the user's arms are split by whole one-second blocks into fine-tuning and held-out parts (``val_share``); the
   held-out part drives early stopping (and the original weights are kept if no epoch beats them);
3. the guard against forgetting: the elbow error on the shipped model's own validation data (the same one-second
   blocks its seed-0 member was validated on, rebuilt from the mocap folder its metadata names) before and after;
   without that folder, on procedural thesis motion (``armnet.motion``) instead, and the report says which.
   ``anchor`` (L2-SP: a penalty pulling the weights back to the original ones) limits how far they move.

Normalisation stays the original's (inside the graph), so the personalised model reads inputs the same way.
"""

from __future__ import annotations

import copy
import os
import re
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from armnet import armspec
from armnet import model as armodel

from training import data, evaluate, pipeline
from training.data import Arm, Patterns
from training.export import export, metadata
from training.nets import ArmMLP, Ensemble, FirstInputs, ThesisMLP
from training.train import History, TrainConfig, evaluate_loss, fit


@dataclass
class PersonaliseConfig:
    """Fine-tuning settings: AdamW at a small learning rate, early stopping on the held-out part of the takes."""

    lr: float = 1e-3
    max_epochs: int = 30
    patience: int = 5
    batch_size: int = 256
    val_share: float = 0.2
    anchor: float = 0.0        # L2-SP weight: sum((w - w0)^2) * anchor added to the loss
    seed: int = 0
    threads: int = 1           # torch threads: one is ~10x faster than two on a busy two-core machine
    adapt: str = "all"         # which parameters move: see ADAPT


ADAPT = {
    "all": "every weight and bias of every member",
    "bias": "the biases only (BitFit, Ben Zaken et al. 2022): a shift of each layer's pre-activations; the first "
            "layer's is a shift of the normalised inputs seen through its weights, the last one's a constant offset "
            "of the output",
    "last": "the output layer of each member (weights and bias); the hidden features stay the general model's",
}


# --------------------------------------------------------------------------------------- ONNX back to PyTorch
def _mlp_from(sd: dict[str, torch.Tensor]) -> torch.nn.Module:
    """An ArmMLP or ThesisMLP from its ``state_dict`` (keys without the member prefix)."""
    if "x_mean" in sd:
        ws = [sd[k] for k in sorted((k for k in sd if re.fullmatch(r"net\.\d+\.weight", k)),
                                    key=lambda k: int(k.split(".")[1]))]
        if not ws:
            raise ValueError("no layers")
        net = ArmMLP(ws[0].shape[1], tuple(w.shape[0] for w in ws[:-1]), ws[-1].shape[0])
    else:
        ws = [sd[k] for k in sorted((k for k in sd if re.fullmatch(r"layers\.\d+\.weight", k)),
                                    key=lambda k: int(k.split(".")[1]))]
        if not ws:
            raise ValueError("no layers")
        net = ThesisMLP(ws[0].shape[1], tuple(w.shape[0] for w in ws[:-1]), ws[-1].shape[0])
    net.load_state_dict(sd, strict=True)
    return net


def _member_from(sd: dict[str, torch.Tensor]) -> torch.nn.Module:
    if any(k.startswith("net.x_mean") or k.startswith("net.layers.") for k in sd):  # FirstInputs(net)
        inner = {k[4:]: v for k, v in sd.items() if k.startswith("net.")}
        net = _mlp_from(inner)
        n = int(inner["x_mean"].shape[0]) if "x_mean" in inner else int(next(iter(inner.values())).shape[1])
        return FirstInputs(net, n)
    return _mlp_from(sd)


def load_torch(path) -> tuple[torch.nn.Module, dict]:
    """(network, metadata) of a model file written by :mod:`training.export`, as trainable PyTorch modules.

    Raises ``ValueError`` naming the file when its graph is not one this package exports (then it cannot be
    fine-tuned, only used) or when the rebuilt network does not reproduce onnxruntime's outputs."""
    path = Path(path)
    _, meta = armodel.load_onnx(path)
    proto = onnx.load(str(path))
    sd = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in proto.graph.initializer}
    try:
        if any(k.startswith("members.") for k in sd):
            idx = sorted({int(k.split(".")[1]) for k in sd if k.startswith("members.")})
            members = [_member_from({k[len(f"members.{i}."):]: v for k, v in sd.items()
                                     if k.startswith(f"members.{i}.")}) for i in idx]
            net: torch.nn.Module = Ensemble(members)
        else:
            net = _mlp_from({k: v for k, v in sd.items() if not k.startswith("onnx::")})
    except (ValueError, RuntimeError, KeyError, IndexError) as exc:
        raise ValueError(f"{path}: cannot rebuild its network for fine-tuning ({exc}); personalise a model that "
                         f"python -m training exported") from None
    net = net.float().eval()
    x = np.random.default_rng(0).normal(size=(256, int(meta["input"]["size"]))).astype(np.float32)
    with torch.no_grad():
        ref = net(torch.from_numpy(x)).numpy()
    diff = float(np.max(np.abs(armodel.OnnxPredictor(path).run(x) - ref)))
    if not diff <= 1e-4:
        raise ValueError(f"{path}: the rebuilt network differs from the file's by {diff:.3g}; cannot fine-tune it")
    return net, meta


def kind_of(meta: dict) -> pipeline.Kind:
    """The :class:`training.pipeline.Kind` (spec, layout) a model file declares."""
    f, s = meta["features"], meta["arm_spec"]
    return pipeline.Kind((s["name"], int(s["version"])), (f["name"], int(f["version"]), dict(f.get("params") or {})),
                         (), TrainConfig(), str(meta.get("training", {}).get("description", "")),
                         str(meta.get("normalisation", "")))


# ------------------------------------------------------------------------------------------ forgetting guard
def _mocap_dir(mocap) -> Path | None:
    d = mocap or os.environ.get("ARMNET_MOCAP_DIR")
    return Path(d) if d and Path(d).is_dir() else None


def reference_arms(meta: dict, mocap=None, max_frames: int | None = None) -> tuple[list[Arm], list[np.ndarray], str]:
    """The shipped model's own validation data: (arms, per-arm frame masks, description).

    With the mocap folder (``mocap`` or ``ARMNET_MOCAP_DIR``) and a model whose metadata names its training
    performers: the one-second blocks its seed-0 member was validated on (``training.pipeline.train_kind``'s split
    of the same arms). Otherwise procedural thesis motion for users A–F (``armnet.motion``), every frame."""
    tr = meta.get("training", {})
    root = _mocap_dir(mocap)
    performers = tr.get("performers")
    if root is not None and performers:
        arms = pipeline.load_mocap_arms(root, performers=tuple(performers))
        if arms:
            kind = kind_of(meta)
            spec = armspec.get_spec(*kind.spec)
            seed = int(tr.get("seeds", [tr.get("seed", 0)])[0])
            rng = np.random.default_rng(seed)
            arms = [replace(a, labels=dict(a.labels, origin=i)) for i, a in enumerate(arms)]
            p = data.patterns(arms, kind.layout, spec)
            _, val = data.split_train_val(p, 0.1, rng)
            val_blocks = set(np.unique(val.block).tolist())
            masks = []
            for i, a in enumerate(arms):
                block = i * 1_000_000 + np.floor((a.t - a.t[0]) / 1.0).astype(np.int64)
                masks.append(np.isin(block, list(val_blocks)))
            keep = [k for k, m in enumerate(masks) if m.any()]
            return ([arms[k] for k in keep], [masks[k] for k in keep],
                    f"validation blocks of the model's seed-{seed} member (performers {', '.join(performers)})")
    from armnet.body import THESIS_USERS
    from armnet.motion import task_motion

    arms = []
    for user in "ADF":  # the largest, a middle and the smallest user of table A.1
        for task in ("rand", "rot"):
            motion = task_motion(task, THESIS_USERS[user], seed=7, duration_s=10.0, rate_hz=30.0)
            arms += [a for a in data.arms_from_motion(motion, {"user": user, "task": task}, sides=("right",))]
    arms = [data.clean(a)[0] for a in arms]
    return arms, [np.ones(len(a), bool) for a in arms], "procedural thesis motion, users A, D, F rand/rot 10 s each (no mocap folder)"


def elbow_error_cm(predictor, arms: list[Arm], masks: list[np.ndarray] | None = None) -> dict:
    """Elbow error with and without IK (cm) over the masked frames of ``arms`` (whole arms are predicted, so
    temporal models see their real history)."""
    res = evaluate.run(predictor, arms)
    if masks is not None:
        for r, m in zip(res, masks, strict=True):
            r.arm = r.arm.subset(m)
            r.elbow_pred, r.elbow_ik = r.elbow_pred[m], r.elbow_ik[m]
    return evaluate.summary(res)


# --------------------------------------------------------------------------------------------------- training
def _param_anchor(net: torch.nn.Module):
    return [p.detach().clone() for p in net.parameters()]


def trainable(net: torch.nn.Module, adapt: str) -> list[torch.nn.Parameter]:
    """The parameters ``adapt`` (a key of :data:`ADAPT`) lets move (ValueError when none, flags untouched); every
    other parameter of ``net`` gets ``requires_grad = False``."""
    if adapt not in ADAPT:
        raise ValueError(f"personalise: adapt must be one of {', '.join(ADAPT)}, not {adapt!r}")
    if adapt == "all":
        chosen = list(net.parameters())
    elif adapt == "bias":
        chosen = [p for name, p in net.named_parameters() if name.endswith("bias")]
    else:  # the last Linear of every MLP (each member's output layer)
        chosen = []
        for m in net.modules():
            if isinstance(m, ArmMLP | ThesisMLP):
                chosen += list([x for x in m.modules() if isinstance(x, torch.nn.Linear)][-1].parameters())
    if not chosen:
        raise ValueError(f"personalise: adapt={adapt!r} leaves no parameter to fine-tune in this network")
    ids = {id(p) for p in chosen}
    for p in net.parameters():
        p.requires_grad_(id(p) in ids)
    return chosen


def fine_tune(net: torch.nn.Module, train_p: Patterns, val_p: Patterns, cfg: PersonaliseConfig, weighted: bool,
              progress: bool = True, on_epoch=None) -> tuple[History, float]:
    """Fine-tune ``net`` in place (normalisation kept; only :func:`trainable`'s ``cfg.adapt`` parameters move);
    returns (history, the original's held-out loss). Keeps the original weights when no epoch beats them on the
    held-out patterns."""
    wrapped = net if not hasattr(net, "set_normalisation") else Ensemble([net])  # fit() must not renormalise
    before = evaluate_loss(wrapped, val_p, weighted)
    original = copy.deepcopy(net.state_dict())
    tc = TrainConfig(optimizer="adamw", lr=cfg.lr, weight_decay=0.0, batch_size=cfg.batch_size,
                     max_epochs=cfg.max_epochs, patience=cfg.patience, seed=cfg.seed, progress=progress)
    from training.experiments import torch_threads

    flags = [p.requires_grad for p in net.parameters()]
    try:
        trainable(net, cfg.adapt)
        if cfg.anchor > 0:  # after trainable: its hooks go on the parameters that move
            wrapped = _L2SP(wrapped, cfg.anchor)
        with torch_threads(cfg.threads):
            hist = fit(wrapped, train_p, val_p, tc, weighted=weighted, desc="personalise", on_epoch=on_epoch)
    finally:  # the network's flags as they were, whatever happened
        for p, flag in zip(net.parameters(), flags, strict=True):
            p.requires_grad_(flag)
    if not hist.best_val < before:
        net.load_state_dict(original)
        hist.best_epoch = -1
    return hist, before


class _L2SP(torch.nn.Module):
    """Training-time wrapper: the gradient of ``anchor * sum((w - w0)^2)`` is added through a hook on every
    parameter (L2-SP, Li et al. 2018), so ``fit`` needs no change; forward is the wrapped network's."""

    def __init__(self, net: torch.nn.Module, anchor: float):
        super().__init__()
        self.net = net
        self._w0 = _param_anchor(net)
        for p, w0 in zip(net.parameters(), self._w0, strict=True):
            if p.requires_grad:  # parameters frozen by ``adapt`` have no gradient to add to
                p.register_hook(lambda g, p=p, w0=w0: g + 2.0 * anchor * (p.detach() - w0))

    def forward(self, x):
        return self.net(x)


def personalise(model_path, arms: list[Arm], out, *, cfg: PersonaliseConfig | None = None, data_summary=None,
                reference: tuple | None = None, mocap=None, progress: bool = True, on_epoch=None) -> dict:
    """Fine-tune ``model_path`` (None: the shipped model) on ``arms`` and export it to ``out``; returns the report
    (also stored in the new file's metadata): held-out elbow error before/after, the forgetting guard's
    before/after, epochs and seconds. ``reference`` = (arms, masks, description) overrides
    :func:`reference_arms`."""
    cfg = cfg or PersonaliseConfig()
    t0 = time.time()
    model_path = Path(model_path) if model_path else armodel.default_model_path()
    net, meta = load_torch(model_path)
    kind = kind_of(meta)
    spec = armspec.get_spec(*kind.spec)
    if not arms:
        raise ValueError("personalise: no arms to fine-tune on")
    rng = np.random.default_rng(cfg.seed)
    from training.takes_data import split_arms

    tune_arms, held_arms = split_arms(arms, cfg.val_share, rng)
    if not held_arms or not tune_arms:
        raise ValueError(f"personalise: {data.n_frames(arms)} frames are too few to hold out {cfg.val_share:.0%}")
    tune_p = data.shuffled(data.patterns(tune_arms, kind.layout, spec), rng)
    held_p = data.patterns(held_arms, kind.layout, spec)
    original = armodel.OnnxPredictor(model_path)
    held_before = elbow_error_cm(original, held_arms)
    hist, loss_before = fine_tune(net, tune_p, held_p, cfg, weighted=spec.name == "swivel", progress=progress,
                                  on_epoch=on_epoch)
    seconds_tune = time.time() - t0
    name = f"{meta.get('name', model_path.stem)}-personal-{'-'.join(sorted({str(a.labels.get('user', '?')) for a in arms}))}"
    training = {
        "personalised_from": {"name": meta.get("name"), "file": model_path.name,
                              "training": {k: meta.get("training", {}).get(k) for k in ("performers", "held_out", "kind",
                                                                                         "shape", "command")}},
        "data": data_summary or {"frames": data.n_frames(arms)},
        "fine_tune": {"lr": cfg.lr, "anchor": cfg.anchor, "adapt": cfg.adapt, "max_epochs": cfg.max_epochs, "patience": cfg.patience,
                      "val_share": cfg.val_share, "seed": cfg.seed, "tune_patterns": len(tune_p),
                      "held_out_patterns": len(held_p), "epochs": len(hist.val), "best_epoch": hist.best_epoch,
                      "held_out_loss_before": loss_before, "held_out_loss_after": min(hist.best_val, loss_before),
                      "kept_original": hist.best_epoch < 0},
        "shape": getattr(net, "shape", ""), "kind": meta.get("training", {}).get("kind", ""),
        "command": "python -m training train --takes <dir> --from-model <model>",
    }
    out = Path(out)
    path = export(net, metadata(kind.layout, spec, name, kind.normalisation, float(meta.get("frame_rate_hz", 30.0)),
                                training, {}), out, tune_p.x[:2000])
    personal = armodel.OnnxPredictor(path)
    held_after = elbow_error_cm(personal, held_arms)
    seconds = time.time() - t0
    ref_arms, ref_masks, ref_what = reference if reference is not None else reference_arms(meta, mocap)
    guard = {"data": ref_what, "before": elbow_error_cm(original, ref_arms, ref_masks)["with_ik"],
             "after": elbow_error_cm(personal, ref_arms, ref_masks)["with_ik"]}
    guard["increase_cm"] = guard["after"]["mean_cm"] - guard["before"]["mean_cm"]
    errors = {"held_out_takes": {"before": held_before, "after": held_after}, "forgetting_guard": guard}
    set_errors(path, errors)  # the same graph, now with what was measured
    seconds_guard = time.time() - t0 - seconds
    return {"model": str(path), "name": name, "training": training, "errors": errors,
            "history": hist.as_dict(), "seconds_fine_tune": round(seconds_tune, 2),
            "seconds_guard": round(seconds_guard, 2),
            "seconds": round(time.time() - t0, 2)}


def set_errors(path, errors: dict) -> None:
    """Replace the ``errors`` of a model file's ``armnet`` metadata (graph untouched), re-checked by armnet."""
    import json

    proto = onnx.load(str(path))
    prop = next(p for p in proto.metadata_props if p.key == armodel.METADATA_KEY)
    meta = json.loads(prop.value)
    meta["errors"] = errors
    prop.value = json.dumps(meta, sort_keys=True)
    onnx.save(proto, str(path))
    armodel.load_onnx(path)
