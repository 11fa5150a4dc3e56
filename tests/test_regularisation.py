"""Regularisation plumbing: dropout exports as identity, weight decay reaches AdamW, input noise reaches the batches,
whole performers validate."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from training import data, default_model, pipeline
from training.data import Patterns
from training.export import to_onnx_bytes
from training.nets import ArmMLP
from training.synthetic import synthetic_arms
from training.train import TrainConfig, fit


def _patterns(n: int = 64, d: int = 10, seed: int = 0) -> Patterns:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d)).astype(np.float32) * np.arange(1, d + 1, dtype=np.float32)
    return Patterns(x, rng.normal(size=(n, 2)).astype(np.float32), np.ones(n, np.float32), np.arange(n) // 8)


def test_dropout_model_exports_as_its_eval_output():
    import onnxruntime as ort

    net = ArmMLP(10, (32, 32), 2, dropout=0.3)
    assert sum(isinstance(m, torch.nn.Dropout) for m in net.net) == 2
    net.set_normalisation(torch.from_numpy(_patterns().x))
    x = torch.from_numpy(_patterns(seed=1).x)
    net.train()
    assert not torch.allclose(net(x), net(x))  # dropout is live while training
    net.eval()
    with torch.no_grad():
        ref = net(x).numpy()
    sess = ort.InferenceSession(to_onnx_bytes(net, 10), providers=["CPUExecutionProvider"])
    out = sess.run(None, {sess.get_inputs()[0].name: x.numpy()})[0]
    assert np.max(np.abs(out - ref)) < 1e-4
    assert pipeline.make_net(pipeline.get_kind("frame", dropout=0.1)).net[2].p == 0.1


def test_weight_decay_and_input_noise_reach_training(monkeypatch):
    seen: dict = {"wd": [], "x": []}
    adamw = torch.optim.AdamW

    def spy_adamw(params, **kw):
        seen["wd"].append(kw["weight_decay"])
        return adamw(params, **kw)

    monkeypatch.setattr(torch.optim, "AdamW", spy_adamw)
    p = _patterns()
    for noise in (0.0, 0.5):
        net = ArmMLP(10, (8,), 2)
        hook = net.register_forward_pre_hook(lambda m, args: seen["x"].append(args[0].clone()) if m.training else None)
        fit(net, p, p, TrainConfig(max_epochs=1, batch_size=len(p), weight_decay=3e-2, input_noise=noise,
                                   progress=False))
        hook.remove()
    assert seen["wd"] == [3e-2, 3e-2]
    clean, noisy = seen["x"]
    assert torch.equal(clean.sort(0).values, torch.from_numpy(p.x).sort(0).values)  # no noise: the inputs as they are
    ratio = ((noisy - torch.from_numpy(p.x)[_order(p)]).std(0) / torch.from_numpy(p.x).std(0))
    assert torch.all((ratio > 0.3) & (ratio < 0.7))  # 0.5 sd of every input, in its own units


def _order(p: Patterns) -> torch.Tensor:
    """The first epoch's pattern order of :func:`training.train.fit` with seed 0 (its generator's first draw)."""
    return torch.randperm(len(p), generator=torch.Generator().manual_seed(0))


def test_performer_split_holds_out_whole_performers():
    arm = synthetic_arms(1, seconds=40.0)[0]
    arms = [replace(arm.subset(slice(0, n)), labels={"performer": p})
            for p, n in (("a", 100), ("b", 120), ("c", 900), ("d", 880))]
    train, val = default_model.performer_split(arms, 0.1, np.random.default_rng(0))
    val_p, train_p = {a.labels["performer"] for a in val}, {a.labels["performer"] for a in train}
    assert val_p and not val_p & train_p and val_p | train_p == {"a", "b", "c", "d"}
    assert data.n_frames(val) <= 0.2 * data.n_frames(arms)  # the large performers stay for training


def test_recipe_passes_regularisers_to_every_member_and_exports(tmp_path):
    arms = synthetic_arms(3, seconds=8.0)
    net, kind, _, summary = default_model.train_recipe(
        arms, seeds=(0,), max_epochs=1, progress=False, train={"dropout": 0.2, "input_noise": 0.1},
        hidden=(16,), frame_hidden=(8, 8), val_performers=0.3)
    assert kind.config.dropout == 0.2 and kind.config.input_noise == 0.1
    assert [m.shape if hasattr(m, "x_mean") else m.net.shape for m in net.members] == ["46x16x2", "10x8x8x2"]
    drops = [m.p for m in net.modules() if isinstance(m, torch.nn.Dropout)]
    assert drops == [0.2] * 3
    assert len(summary["val_performers"]) == 1 and summary["input_noise"] == 0.1
    assert pipeline.export_kind(net, kind, tmp_path / "m.onnx", "m", arms).stat().st_size > 0
