"""training: real torch training on procedural takes, leakage-free sets, cleaning, export checked by onnxruntime."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest
import torch

from armnet import armspec
from armnet import features as feats
from armnet.model import OnnxPredictor
from training import data, evaluate, pipeline
from training.nets import ThesisMLP
from training.procedural import procedural_arms
from training.synthetic import synthetic_arms
from training.train import TrainConfig, fit, plot_curves


@pytest.fixture(scope="module")
def rot_arms():
    return procedural_arms(["A"], ["rot"], [1, 2, 3])


def test_thesis_mlp_learns_procedural_takes_within_bounded_epochs(rot_arms, tmp_path):
    kind = pipeline.get_kind("thesis", max_epochs=25, patience=25)
    train_arms, test_arm = rot_arms[:2], rot_arms[2]
    net, hist, summary = pipeline.train_kind(kind, train_arms, seed=0, progress=False)
    assert isinstance(net, ThesisMLP) and net.shape == "6x8x8x2"
    assert summary["epochs"] <= 25
    # lowest validation error well below what the untrained network (and a constant guess) makes
    spec = armspec.get_spec("thesis-pitch-yaw", 1)
    p = data.patterns(train_arms, kind.layout, spec)
    const = 0.5 * float(((p.y - p.y.mean(0)) ** 2).sum(1).mean())
    assert hist.best_val < 0.25 * const
    assert hist.val[hist.best_epoch] == min(hist.val) and hist.val[0] > hist.best_val
    # in thesis RMS units (5.4): sqrt(mean SSE) with SSE = 1/2 sum E^2; the thesis reached about 0.006-0.01
    assert np.sqrt(hist.best_val) < 0.03
    # the exported file predicts elbows on the unseen third run better than the constant-direction guess
    path = pipeline.export_kind(net, kind, tmp_path / "thesis.onnx", "thesis", train_arms)
    res = evaluate.run(OnnxPredictor(path), [test_arm])
    err = evaluate.summary(res)
    assert err["with_ik"]["mean_cm"] < 6.0
    assert err["with_ik"]["mean_cm"] <= err["without_ik"]["mean_cm"] + 1e-9
    png = plot_curves(hist, tmp_path / "curves.png", "thesis")
    assert png.stat().st_size > 1000
    assert evaluate.plot_arm(res[0], tmp_path / "arm.png", "t").stat().st_size > 1000


def test_backprop_matches_appendix_b_update_for_one_pattern():
    """batch_size 1, SSE/2 loss and SGD momentum are exactly appendix B's delta rule with momentum."""
    torch.manual_seed(0)
    net = ThesisMLP(6, (3,), 2)
    x, t = torch.rand(1, 6), torch.rand(1, 2)
    w1, b1 = net.layers[0].weight.detach().clone(), net.layers[0].bias.detach().clone()
    w2, b2 = net.layers[1].weight.detach().clone(), net.layers[1].bias.detach().clone()
    p = data.Patterns(x.numpy(), t.numpy(), np.ones(1, np.float32), np.zeros(1, np.int64))
    eta = 0.3
    fit(net, p, p, TrainConfig(optimizer="backprop", lr=eta, momentum=0.9, batch_size=1, max_epochs=1, patience=5,
                               progress=False), weighted=False)
    h = torch.sigmoid(x @ w1.T + b1)
    o = torch.sigmoid(h @ w2.T + b2)
    d_k = o * (1 - o) * (t - o)                      # (1) output deltas
    d_h = h * (1 - h) * (d_k @ w2)                   # hidden deltas
    torch.testing.assert_close(net.layers[1].weight.detach(), w2 + eta * d_k.T @ h)
    torch.testing.assert_close(net.layers[0].weight.detach(), w1 + eta * d_h.T @ x)
    torch.testing.assert_close(net.layers[0].bias.detach(), b1 + eta * d_h[0])


def test_swivel_window_model_trains_and_exports_within_1e5(tmp_path):
    arms = synthetic_arms(6, seed=1, seconds=12)
    kind = replace(pipeline.get_kind("window", hidden=(64, 64), max_epochs=12), layout=("hand6d-window", 1,
                                                                                         {"lags_s": [1 / 30, 4 / 30]}))
    net, hist, s = pipeline.train_kind(kind, arms[:5], seed=0, progress=False, augment={"proportions": 1})
    path = pipeline.export_kind(net, kind, tmp_path / "w.onnx", "w", arms)  # raises if ORT differs by > 1e-5
    pred = OnnxPredictor(path)
    x = data.patterns(arms[5:], kind.layout, armspec.get_spec("swivel", 1)).x
    with torch.no_grad():
        assert np.max(np.abs(pred.run(x) - net(torch.from_numpy(x)).numpy())) < 1e-5
    err = evaluate.summary(evaluate.run(pred, arms[5:]))["with_ik"]["mean_cm"]
    assert err < 3.0


def test_seeded_training_is_reproducible():
    arms = synthetic_arms(2, seed=4, seconds=8)
    kind = pipeline.get_kind("frame", hidden=(16,), max_epochs=3)
    a = pipeline.train_kind(kind, arms, seed=7, progress=False)[1].val
    b = pipeline.train_kind(kind, arms, seed=7, progress=False)[1].val
    c = pipeline.train_kind(kind, arms, seed=8, progress=False)[1].val
    assert a == b and a != c


def test_cleaning_counts_duplicates_and_impossible_arms():
    arm = synthetic_arms(1, seed=0, seconds=4)[0]
    pos, rot, elbow = arm.hand_pos.copy(), arm.hand_rot.copy(), arm.elbow.copy()
    pos[11:15], rot[11:15] = pos[10], rot[10]            # a frozen sensor: 4 repeats
    elbow[30] += [0.0, 0.3, 0.0]                          # an elbow 30 cm off: impossible upper arm
    pos[50] = [9.0, 0.0, 0.0]                             # out of range
    pos[60, 0] = np.nan
    bad = replace(arm, hand_pos=pos, hand_rot=rot, elbow=elbow)
    cleaned, rep = data.clean(bad)
    assert (rep.duplicates, rep.impossible_lengths, rep.out_of_range, rep.not_finite) == (4, 1, 1, 1)
    assert rep.kept == len(arm) - 7 == len(cleaned)


def test_training_and_validation_share_no_pattern():
    arms = synthetic_arms(3, seed=2)
    p = data.patterns(arms, ("hand6d", 1, {}), armspec.get_spec("swivel", 1))
    tr, va = data.split_train_val(p, 0.1, np.random.default_rng(0))
    assert len(tr) + len(va) == len(p) and 0.03 < len(va) / len(p) < 0.2
    assert not set(map(bytes, tr.x)) & set(map(bytes, va.x))
    assert not set(tr.block) & set(va.block)


def test_window_features_are_causal_and_rate_independent():
    arm = synthetic_arms(1, seed=6, seconds=3)[0]
    lay = ("hand6d-window", 1, {"lags_s": [0.1, 0.2]})
    x = feats.encode(*lay, arm.hand_pos, arm.hand_rot, arm.measurements, arm.t)
    pos = arm.hand_pos.copy()
    pos[50:] += 0.1                                       # change the future
    y = feats.encode(*lay, pos, arm.hand_rot, arm.measurements, arm.t)
    np.testing.assert_array_equal(x[:50], y[:50])
    assert np.abs(x[50:] - y[50:]).max() > 0.01
    # the same motion sampled at twice the rate gives nearly the same velocity inputs
    fine = synthetic_arms(1, seed=6, seconds=3, rate_hz=60)[0]
    xf = feats.encode(*lay, fine.hand_pos, fine.hand_rot, fine.measurements, fine.t)
    np.testing.assert_allclose(xf[::2][10:], x[10:len(xf[::2])], atol=0.05)


def test_proportion_augmentation_keeps_joint_angles():
    arm = synthetic_arms(1, seed=8, seconds=2)[0]
    big = data.rescale_arm(arm, arm.measurements.upper_arm_m * 1.1, arm.measurements.forearm_m * 0.9, 1.05)
    np.testing.assert_allclose(np.linalg.norm(big.elbow - big.shoulder, axis=1), big.measurements.upper_arm_m)
    np.testing.assert_allclose(np.linalg.norm(big.hand_pos - big.elbow, axis=1), big.measurements.forearm_m)
    np.testing.assert_allclose(big.measurements.shoulder, arm.shoulder * 1.05)
    unit = lambda v: v / np.linalg.norm(v, axis=1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(unit(big.elbow - big.shoulder), unit(arm.elbow - arm.shoulder), atol=1e-9)
    np.testing.assert_allclose(unit(big.hand_pos - big.elbow), unit(arm.hand_pos - arm.elbow), atol=1e-9)
    np.testing.assert_array_equal(big.hand_rot, arm.hand_rot)


@pytest.mark.skipif(not os.environ.get("ARMNET_MOCAP_DIR"), reason="ARMNET_MOCAP_DIR not set")
def test_mocap_arms_load_labelled_and_clean():
    rep = data.CleanReport()
    arms = pipeline.load_mocap_arms(os.environ["ARMNET_MOCAP_DIR"], performers=("cmu13",), report=rep)
    assert len(arms) == 2 and {a.labels["side"] for a in arms} == {"right", "left"}
    assert rep.kept == sum(len(a) for a in arms) > 1000
    for a in arms:
        np.testing.assert_allclose(np.linalg.norm(a.elbow - a.shoulder, axis=1), a.measurements.upper_arm_m,
                                   atol=0.01)
        assert a.shoulder[0] < 0     # right shoulder (left arms are mirrored) at -X


def test_ensemble_is_the_mean_of_its_members_and_exports(tmp_path):
    from training.export import export, metadata
    from training.nets import ArmMLP, Ensemble

    torch.manual_seed(3)
    lay = ("hand6d", 1, {})
    members = [ArmMLP(10, (8,), 2), ArmMLP(10, (8,), 2)]
    x = torch.randn(50, 10)
    for m in members:
        m.set_normalisation(x * (1 + torch.rand(1)))
    ens = Ensemble(members).eval()
    with torch.no_grad():
        torch.testing.assert_close(ens(x), (members[0](x) + members[1](x)) / 2)
    path = export(ens, metadata(lay, armspec.get_spec("swivel", 1), "e", ""), tmp_path / "e.onnx", x.numpy())
    assert OnnxPredictor(path).run(x.numpy()).shape == (50, 2)


def test_window_layout_starts_with_the_per_frame_layout():
    """What lets per-frame members (training.nets.FirstInputs) sit inside a window-layout ensemble."""
    arm = synthetic_arms(1, seed=9, seconds=2)[0]
    frame = feats.encode("hand6d", 1, {}, arm.hand_pos, arm.hand_rot, arm.measurements)
    window = feats.encode("hand6d-window", 1, {}, arm.hand_pos, arm.hand_rot, arm.measurements, arm.t)
    np.testing.assert_array_equal(window[:, :10], frame)
    from training.nets import ArmMLP, FirstInputs

    net = ArmMLP(10, (4,), 2).eval()
    with torch.no_grad():
        torch.testing.assert_close(FirstInputs(net, 10)(torch.from_numpy(window)), net(torch.from_numpy(frame)))


def test_swivel_mixture_outputs_its_most_likely_hypothesis_and_learns_two_modes(tmp_path):
    """An ambiguous swivel (two equally likely answers for the same input): a plain regression averages them
    (the output shrinks towards the origin), the winner-takes-all mixture keeps one answer on the unit circle;
    the exported graph outputs the most likely hypothesis, equal to PyTorch's."""
    from training.export import export, metadata
    from training.nets import SwivelMixture
    from training.train import TrainConfig, fit

    torch.manual_seed(0)
    n = 2000
    x = torch.randn(n, 10)
    angle = 0.5 * x[:, 0] + torch.where(torch.rand(n) < 0.5, 0.0, 2.0)  # two answers, 2 rad apart
    y = torch.stack([torch.cos(angle), torch.sin(angle)], 1)
    p = data.Patterns(x.numpy(), y.numpy(), np.ones(n, np.float32), np.arange(n) // 50)
    net = SwivelMixture(10, (32, 32), k=2)
    fit(net, p, p.take(np.arange(500)), TrainConfig(max_epochs=15, batch_size=64, progress=False, patience=15))
    with torch.no_grad():
        u, logits = net.hypotheses(x[:500])
        out = net(x[:500])
        picked = u[torch.arange(500), logits.argmax(1)]
    torch.testing.assert_close(out, picked)
    gap = torch.atan2(u[:, 0, 1] * u[:, 1, 0] - u[:, 0, 0] * u[:, 1, 1], (u[:, 0] * u[:, 1]).sum(1)).abs()
    assert float(gap.median()) > 1.5                # the two hypotheses found the two answers
    assert float(out.norm(dim=1).median()) > 0.75   # a pick: the average of the two has norm cos(1 rad) = 0.54
    path = export(net, metadata(("hand6d", 1, {}), armspec.get_spec("swivel", 1), "m", ""), tmp_path / "m.onnx",
                  x[:500].numpy())  # raises if onnxruntime differs from PyTorch
    assert OnnxPredictor(path).run(x[:5].numpy()).shape == (5, 2)


def test_loss_options_weigh_patterns_by_the_ik_circle():
    """``sse``: SSE/2 x r^2 (the squared elbow distance, halved); ``dist``: r x chord (the elbow distance);
    ``flex``: SSE/2 x r^3 / FLEX_REF_M (flexed arms, large circles, weigh more)."""
    from training.train import FLEX_REF_M, _pattern_loss

    out, y = torch.tensor([[1.0, 0.0], [0.0, 1.0]]), torch.tensor([[0.0, 1.0], [0.0, 1.0]])
    w = torch.tensor([0.1, 0.2])
    torch.testing.assert_close(_pattern_loss(out, y, w, True), torch.tensor([0.01, 0.0]))
    torch.testing.assert_close(_pattern_loss(out, y, w, True, "dist"), torch.tensor([0.1 * 2**0.5, 0.0]), atol=1e-3,
                               rtol=0)
    torch.testing.assert_close(_pattern_loss(out, y, w, True, "flex"), torch.tensor([0.001 / FLEX_REF_M, 0.0]))
