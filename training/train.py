"""Training loops: backpropagation with momentum for the thesis network (appendix B), AdamW for modern models;
both with early stopping on the validation error (3.3.1), seeded, with a progress bar and a curves PNG."""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from training.data import Patterns


@dataclass
class TrainConfig:
    """How to train. ``optimizer`` "backprop" is appendix B: per-pattern SSE/2 gradients summed over a
    small batch (``batch_size`` 1 is the thesis exactly), learning rate ``lr`` (η) and ``momentum`` (α);
    "adamw" is the modern default. Training stops after ``max_epochs`` or ``patience`` epochs without a new lowest
    validation error, and the weights of the lowest validation error are kept. Regularisers: ``weight_decay``
    (AdamW's decoupled decay), ``dropout`` (the share of hidden units :class:`training.nets.ArmMLP` drops while
    training) and ``input_noise`` (the standard deviation of Gaussian noise added to every training batch's inputs,
    in units of each input's training standard deviation, i.e. on the normalised features); ``noise_columns``
    ``((start, stop, sd), ...)`` gives the input columns ``start:stop`` that noise level instead (e.g. stronger
    noise on context inputs)."""

    optimizer: str = "adamw"
    lr: float = 3e-3
    momentum: float = 0.9
    weight_decay: float = 1e-5
    batch_size: int = 256
    max_epochs: int = 40
    patience: int = 8
    loss: str = "sse"  # "sse": SSE/2 (times w^2); "dist": sqrt(SSE) (times w), the elbow distance itself;
    #                    "flex": SSE/2 times w^3 / FLEX_REF_M (hard, flexed postures weigh more)
    dropout: float = 0.0
    input_noise: float = 0.0
    noise_columns: tuple = ()
    seed: int = 0
    progress: bool = True
    extra: dict = field(default_factory=dict)


@dataclass
class History:
    """Per-epoch errors: ``train``/``val`` are the mean loss per pattern (SSE/2 units for the thesis net)."""

    train: list[float] = field(default_factory=list)
    val: list[float] = field(default_factory=list)
    best_epoch: int = -1
    best_val: float = math.inf
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


FLEX_REF_M = 0.15  # loss "flex": the IK circle radius at which a pattern weighs as with "sse"
TORCH_THREADS = 1  # intra-op threads: these nets are small; on a busy 2-core machine two threads are 10-40x slower


def set_seed(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    torch.set_num_threads(TORCH_THREADS)


def _pattern_loss(out: torch.Tensor, y: torch.Tensor, w: torch.Tensor, weighted: bool, loss: str = "sse") -> torch.Tensor:
    """Per-pattern loss (B,): SSE/2 (3.5), times the squared weight for weighted (elbow-scaled) targets; with
    ``loss="dist"`` the square root of 2 SSE times the weight (for swivel targets: about the elbow distance, m)."""
    sse = 0.5 * ((out - y) ** 2).sum(1)
    if loss == "dist":
        d = torch.sqrt(2 * sse + 1e-8)
        return d * w if weighted else d
    if loss == "flex" and weighted:  # flexed arms (large IK circles) count more: w^3 / FLEX_REF_M
        return sse * w**3 / FLEX_REF_M
    return sse * w**2 if weighted else sse


def evaluate_loss(model: torch.nn.Module, p: Patterns, weighted: bool, batch: int = 65536, loss: str = "sse") -> float:
    """Mean per-pattern loss of ``model`` on ``p``."""
    model.eval()
    total = 0.0
    with torch.no_grad():
        for i in range(0, len(p), batch):
            x, y, w = (torch.from_numpy(a[i:i + batch]) for a in (p.x, p.y, p.w))
            total += float(_pattern_loss(model(x), y, w, weighted, loss).sum())
    return total / max(len(p), 1)


def fit(model: torch.nn.Module, train: Patterns, val: Patterns, cfg: TrainConfig, weighted: bool = True,
        desc: str = "train", on_epoch=None) -> History:
    """Train ``model`` in place; returns the per-epoch history and leaves the best-validation weights loaded.
    ``on_epoch(epoch, history)`` is called after every epoch (progress reporting)."""
    import time

    set_seed(cfg.seed)
    if hasattr(model, "set_normalisation"):
        model.set_normalisation(torch.from_numpy(train.x))
    if cfg.optimizer == "backprop":
        opt = torch.optim.SGD(model.parameters(), lr=cfg.lr, momentum=cfg.momentum)
        sched = None
    elif cfg.optimizer == "adamw":
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.max_epochs, eta_min=cfg.lr * 0.03)
    else:
        raise ValueError(f"unknown optimizer {cfg.optimizer!r} (backprop, adamw)")
    gen = torch.Generator().manual_seed(cfg.seed)
    x_all, y_all, w_all = (torch.from_numpy(a) for a in (train.x, train.y, train.w))
    noise_scale = cfg.input_noise * x_all.std(0).clamp_min(1e-6) if cfg.input_noise > 0 else None
    if cfg.noise_columns:
        sd = torch.full((x_all.shape[1],), float(cfg.input_noise))
        for start, stop, level in cfg.noise_columns:
            sd[int(start):int(stop)] = float(level)
        noise_scale = sd * x_all.std(0).clamp_min(1e-6) if bool((sd > 0).any()) else None
    hist, best_state, t0 = History(), copy.deepcopy(model.state_dict()), time.time()
    bar = tqdm(range(cfg.max_epochs), desc=desc, disable=not cfg.progress, leave=False)
    for epoch in bar:
        model.train()
        order = torch.randperm(len(train), generator=gen)  # randomised order every epoch (4.3.5)
        total = 0.0
        for i in range(0, len(order), cfg.batch_size):
            idx = order[i:i + cfg.batch_size]
            xb = x_all[idx]
            if noise_scale is not None:
                xb = xb + noise_scale * torch.randn(xb.shape, generator=gen)
            if hasattr(model, "pattern_loss"):  # a model with its own training loss (training.nets.SwivelMixture)
                loss = model.pattern_loss(xb, y_all[idx], w_all[idx])
            else:
                loss = _pattern_loss(model(xb), y_all[idx], w_all[idx], weighted, cfg.loss)
            # backprop sums per-pattern gradients (appendix B); AdamW averages them
            step_loss = loss.sum() if cfg.optimizer == "backprop" else loss.mean()
            opt.zero_grad(set_to_none=True)
            step_loss.backward()
            opt.step()
            total += float(loss.detach().sum())
        if sched is not None:
            sched.step()
        hist.train.append(total / len(train))
        hist.val.append(evaluate_loss(model, val, weighted, loss=cfg.loss))
        if hist.val[-1] < hist.best_val:
            hist.best_val, hist.best_epoch = hist.val[-1], epoch
            best_state = copy.deepcopy(model.state_dict())
        bar.set_postfix(train=f"{hist.train[-1]:.2e}", val=f"{hist.val[-1]:.2e}", best=hist.best_epoch)
        if on_epoch is not None:
            on_epoch(epoch, hist)
        if epoch - hist.best_epoch >= cfg.patience:
            break
    model.load_state_dict(best_state)
    model.eval()
    hist.seconds = time.time() - t0
    return hist


def plot_curves(hist: History, path: Path, title: str, ylabel: str = "mean loss per pattern") -> Path:
    """Training and validation error per epoch (log scale) as a PNG, the best epoch marked."""
    from .experiment_plots import pyplot, save_figure

    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(hist.train, label="training")
    ax.semilogy(hist.val, label="validation")
    if hist.best_epoch >= 0:
        ax.axvline(hist.best_epoch, color="grey", ls=":", label=f"lowest validation (epoch {hist.best_epoch})")
    ax.set_xlabel("epoch")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    return save_figure(fig, path, dpi=110)
